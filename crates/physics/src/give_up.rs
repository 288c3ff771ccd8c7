//! Giving up a check of the design loop early, once a stone cannot end within the displacement
//! limit.

use std::collections::VecDeque;

use nalgebra::Vector3;

/// Seconds between two samples of where the stones are.
const SAMPLE_S: f64 = 0.1;
/// Samples in the window over which a stone's recent travel is measured: 0.5 s.
const WINDOW_SAMPLES: usize = 5;

/// Watches the free stones of a check and says when its end is plain ([`GiveUp::watch`]).
///
/// A check's verdict is on where each stone ends: it stands only if every stone ends less than
/// `limit` from its start. The check gives up on a stone that
/// - is farther than `far` from its start (a fall: it does not come back from there), or
/// - is beyond `limit` by more than [`JITTER`] plus what it could travel back in the time left
///   at the pace of its last 0.5 s (a stone that slid or dropped past the limit and came to
///   rest there).
///
/// Neither is a proof: a stone could in principle be knocked back towards its start. Both are
/// for the design loop's checks, which are many and mostly refute; the global checks of the
/// stages and of the finished structure run to the end.
pub(crate) struct GiveUp {
    limit: f64,
    far: f64,
    end_s: f64,
    dt: f64,
    /// Steps between two samples.
    every: u64,
    /// The last samples of the stones' centres of mass, oldest first.
    history: VecDeque<Vec<Vector3<f64>>>,
}

impl GiveUp {
    /// A watch for a check of time step `dt` that ends at `end_s` seconds, judged on the
    /// displacement `limit`, giving up any stone beyond `far` (at least the limit), metres.
    pub(crate) fn new(limit: f64, far: f64, dt: f64, end_s: f64) -> GiveUp {
        GiveUp {
            limit,
            far: far.max(limit),
            end_s,
            dt,
            every: ((SAMPLE_S / dt).round() as u64).max(1),
            history: VecDeque::with_capacity(WINDOW_SAMPLES + 1),
        }
    }

    /// What the stones' last 0.5 s say of how the check ends, after its step `step` (from 1) at
    /// `time_s`, with the stones' centres of mass `coms` and where they started, `initial` (the
    /// same frame): [`Outlook::Falls`] when a stone is given up (see [`GiveUp`]);
    /// [`Outlook::Stays`] when every stone would end within the limit even at its pace of the
    /// last 0.5 s, and that pace is at most [`QUIET_PACE`] (the stones have come to rest); `None`
    /// while neither can be said.
    pub(crate) fn watch(
        &mut self,
        step: u64,
        time_s: f64,
        coms: &[Vector3<f64>],
        initial: &[Vector3<f64>],
    ) -> Option<Outlook> {
        let displacement = |i: usize| (coms[i] - initial[i]).norm();
        if (0..coms.len()).any(|i| displacement(i) > self.far) {
            return Some(Outlook::Falls);
        }
        if !step.is_multiple_of(self.every) {
            return None;
        }
        let mut outlook = None;
        if self.history.len() == WINDOW_SAMPLES {
            let window_s = (self.every * WINDOW_SAMPLES as u64) as f64 * self.dt;
            let left_s = (self.end_s - time_s).max(0.0);
            let oldest = &self.history[0];
            let pace = |i: usize| (coms[i] - oldest[i]).norm() / window_s;
            let beyond = self.limit + JITTER;
            if (0..coms.len()).any(|i| displacement(i) - pace(i) * left_s > beyond) {
                outlook = Some(Outlook::Falls);
            } else if (0..coms.len())
                .all(|i| pace(i) <= QUIET_PACE && displacement(i) + pace(i) * left_s < self.limit)
            {
                outlook = Some(Outlook::Stays);
            }
            self.history.pop_front();
        }
        self.history.push_back(coms.to_vec());
        outlook
    }
}

/// How far a stone at rest beyond the limit must be beyond it to be given up, metres: a
/// structure at rest jitters by a few tenths of a millimetre, so a stone that came to rest just
/// past the limit may end just within it.
const JITTER: f64 = 0.001;

/// The pace below which a stone counts as at rest, m/s: 1 mm in 0.5 s.
pub(crate) const QUIET_PACE: f64 = 0.002;

/// How a watched check will end ([`GiveUp::watch`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Outlook {
    /// A stone will not end within the displacement limit.
    Falls,
    /// Every stone is at rest and will end within the limit at its pace.
    Stays,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One stone moving along x by `path(t)`, watched every 10 ms step over 5 s with a 2 cm
    /// limit and 20 cm far bound: the time it is given up, if it is.
    fn given_up_at(path: impl Fn(f64) -> f64) -> Option<f64> {
        let dt = 0.01;
        let mut watch = GiveUp::new(0.02, 0.2, dt, 5.0);
        let initial = [Vector3::zeros()];
        (1..=500u64).find_map(|step| {
            let t = step as f64 * dt;
            let coms = [Vector3::new(path(t), 0.0, 0.0)];
            (watch.watch(step, t, &coms, &initial) == Some(Outlook::Falls)).then_some(t)
        })
    }

    #[test]
    fn a_stone_at_rest_beyond_the_limit_is_given_up_once_its_window_is_quiet() {
        // Slides 3 cm in the first 0.2 s and stops: the first full window after it stopped
        // (0.2 s + 0.5 s) shows no pace, and 3 cm is beyond the limit.
        let t = given_up_at(|t| 0.03 * (t / 0.2).min(1.0)).expect("given up");
        assert!((0.69..=0.71).contains(&t), "{t}");
    }

    #[test]
    fn a_stone_within_the_limit_its_jitter_or_creeping_back_is_never_given_up() {
        // At rest at 1.9 cm, and at 2.05 cm (within the jitter of the limit: it may end just
        // within it).
        assert_eq!(given_up_at(|t| 0.019 * (t / 0.2).min(1.0)), None);
        assert_eq!(given_up_at(|t| 0.0205 * (t / 0.2).min(1.0)), None);
        // At 3 cm after 0.2 s, then creeping back towards its start at 4 mm/s: it could end
        // within the limit (it ends at 1.08 cm), so the check goes on to the end.
        assert_eq!(
            given_up_at(|t| if t < 0.2 { 0.15 * t } else { 0.03 - 0.004 * (t - 0.2) }),
            None
        );
    }

    #[test]
    fn a_stone_at_rest_within_the_limit_stays_once_its_window_is_quiet() {
        // Drops 1 cm in the first 0.2 s and lies still: quiet from the window 0.2–0.7 s on.
        let dt = 0.01;
        let mut watch = GiveUp::new(0.02, 0.2, dt, 5.0);
        let initial = [Vector3::zeros()];
        let path = |t: f64| Vector3::new(0.0, 0.0, -0.01 * (t / 0.2).min(1.0));
        let stays = (1..=500u64).find_map(|step| {
            let t = step as f64 * dt;
            (watch.watch(step, t, &[path(t)], &initial) == Some(Outlook::Stays)).then_some(t)
        });
        assert!(stays.is_some_and(|t| (0.69..=0.71).contains(&t)), "{stays:?}");
        // Creeping at 3 mm/s (above the quiet pace) it never stays, and at 1.9 cm, creeping
        // 0.5 mm/s, it would reach the limit in the time left: it does not stay either.
        for path in [|t: f64| 0.003 * t, |t: f64| 0.019 + 0.0005 * t] {
            let mut watch = GiveUp::new(0.02, 0.2, dt, 5.0);
            let outlook = (1..=100u64).find_map(|step| {
                let t = step as f64 * dt;
                watch.watch(step, t, &[Vector3::new(path(t), 0.0, 0.0)], &initial)
            });
            assert_eq!(outlook, None);
        }
    }

    #[test]
    fn a_stone_beyond_the_far_bound_is_given_up_at_once() {
        // Free fall at lunar gravity: 20 cm after √(2 · 0.2 / 1.62) = 0.497 s.
        let t = given_up_at(|t| 0.5 * 1.62 * t * t).expect("given up");
        assert!((0.49..=0.51).contains(&t), "{t}");
    }

    #[test]
    fn a_stone_that_will_still_be_beyond_the_limit_at_its_pace_is_given_up() {
        // At 4 cm and creeping back 1 mm/s: 4 cm − 1 mm/s · (5 s − t) > 2 cm, so it goes at the
        // first full window (samples every 0.1 s, five of them before it: at 0.6 s).
        let t = given_up_at(|t| 0.04 - 0.001 * t).expect("given up");
        assert!((0.59..=0.61).contains(&t), "{t}");
    }
}

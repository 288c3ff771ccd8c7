//! Colours and speed bins of the recording.

use foxglove::messages::Color;

/// Colour of the ground.
pub(crate) const GROUND: Color = rgba(0.55, 0.52, 0.48, 1.0);
/// Colour of the boundary (faint and translucent so the structure stays visible inside it).
pub(crate) const BOUNDARY: Color = rgba(0.75, 0.82, 0.9, 0.12);
/// Colour of the guiding surface (green, half translucent: distinct from the blue→red ramp).
pub(crate) const GUIDE: Color = rgba(0.15, 0.8, 0.3, 0.45);
/// Colour of a rejected candidate (orange warning, not on the blue→red ramp).
pub(crate) const REJECTED: Color = rgba(1.0, 0.55, 0.0, 0.85);

const BLUE: [f64; 3] = [0.12, 0.35, 0.95];
const RED: [f64; 3] = [0.92, 0.12, 0.12];

/// Upper edges in m/s of the speed colour bins 0..=5; bin 6 is everything from 1 m/s up.
pub(crate) const SPEED_BIN_EDGES: [f64; 6] = [0.002, 0.01, 0.03, 0.1, 0.3, 1.0];

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The blue→red ramp at `t` in \[0, 1\] (clamped): blue at 0, red at 1, through violet.
pub(crate) fn ramp(t: f64) -> Color {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    let mix = |i: usize| BLUE[i] + (RED[i] - BLUE[i]) * t;
    rgba(mix(0), mix(1), mix(2), 1.0)
}

/// Colour of the stone placed `order`-th (zero-based) when `expected` stones are expected in all:
/// the first is blue, the `expected`-th and any later one red.
pub(crate) fn placement_colour(order: usize, expected: usize) -> Color {
    if expected <= 1 {
        return ramp(if order == 0 { 0.0 } else { 1.0 });
    }
    ramp(order as f64 / (expected - 1) as f64)
}

/// Support margins at and above this many metres are drawn fully green ([`margin_colour`]).
pub(crate) const MARGIN_GREEN_M: f64 = 0.02;

/// The colour of a stone's margin in the assembly test: red when it needs help to stand (a
/// residual over 10⁻³ of its weight) or has no upward contact, orange when its centre of mass lies
/// outside its upward contacts (it leans on a neighbour), then yellow at a margin of 0 to green
/// at [`MARGIN_GREEN_M`] and more.
pub(crate) fn margin_colour(support_margin: Option<f64>, residual: f64) -> Color {
    match support_margin {
        _ if residual > 1e-3 || !residual.is_finite() => rgba(0.85, 0.05, 0.05, 1.0),
        None => rgba(0.85, 0.05, 0.05, 1.0),
        Some(m) if m.is_nan() || m < 0.0 => rgba(1.0, 0.45, 0.0, 1.0),
        Some(m) => {
            let t = (m / MARGIN_GREEN_M).min(1.0);
            rgba(1.0 - 0.85 * t, 0.85, 0.1, 1.0)
        }
    }
}

/// The colour of a stone's fall when let go ([`super::RunRecorder::write_falls`]): green when it
/// rests on what is under it (a fall within the tolerance), orange within twice the tolerance,
/// red beyond.
pub(crate) fn fall_colour(fall: f64, tolerance: f64) -> Color {
    if fall <= tolerance {
        rgba(0.15, 0.85, 0.1, 1.0)
    } else if fall <= 2.0 * tolerance {
        rgba(1.0, 0.45, 0.0, 1.0)
    } else {
        rgba(0.85, 0.05, 0.05, 1.0)
    }
}

/// The speed bin (0 slowest ..= 6 fastest) of a speed in m/s.
pub(crate) fn speed_bin(speed: f64) -> u8 {
    if !speed.is_finite() {
        return SPEED_BIN_EDGES.len() as u8;
    }
    SPEED_BIN_EDGES.iter().take_while(|&&edge| speed >= edge).count() as u8
}

/// The colour of a speed bin: the blue→red ramp sampled at `bin / 6`.
pub(crate) fn speed_colour(bin: u8) -> Color {
    ramp(f64::from(bin) / SPEED_BIN_EDGES.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends_are_blue_and_red() {
        let first = placement_colour(0, 150);
        let last = placement_colour(149, 150);
        assert!(first.b > first.r && last.r > last.b);
        assert_eq!(placement_colour(500, 150), last);
        assert_eq!(placement_colour(0, 0), first);
    }

    #[test]
    fn margins_go_from_red_through_orange_and_yellow_to_green() {
        let red = margin_colour(Some(0.01), 0.5);
        assert!(red.r > 0.8 && red.g < 0.1);
        assert_eq!(margin_colour(None, 0.0), red);
        let orange = margin_colour(Some(-0.001), 0.0);
        assert!(orange.r == 1.0 && orange.g > 0.3 && orange.g < 0.6);
        let yellow = margin_colour(Some(0.0), 0.0);
        assert!(yellow.r == 1.0 && yellow.g == 0.85);
        let green = margin_colour(Some(MARGIN_GREEN_M), 0.0);
        assert!(green.g > 0.8 && green.r < 0.2);
        assert_eq!(margin_colour(Some(1.0), 0.0), green);
        let half = margin_colour(Some(MARGIN_GREEN_M / 2.0), 0.0);
        assert!(half.r < yellow.r && half.r > green.r);
    }

    #[test]
    fn speed_bins_follow_the_edges() {
        assert_eq!(speed_bin(0.0), 0);
        assert_eq!(speed_bin(0.0019), 0);
        assert_eq!(speed_bin(0.002), 1);
        assert_eq!(speed_bin(0.05), 3);
        assert_eq!(speed_bin(1.0), 6);
        assert_eq!(speed_bin(f64::NAN), 6);
        assert_eq!(speed_colour(0), ramp(0.0));
        assert_eq!(speed_colour(6), ramp(1.0));
    }
}

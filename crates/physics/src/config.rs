//! Parameters of the rigid-body simulation and of the stability verdicts.

/// How a stone's closed mesh becomes a rapier collider.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColliderMode {
    /// The convex hull of the mesh vertices: fast and robust, but it bridges concavities, so a
    /// stone settled on hulls can rest millimetres above the real mesh below it (the shipped
    /// stones' hulls lie up to 2–37 mm from their meshes).
    #[default]
    ConvexHull,
    /// A V-HACD decomposition into convex parts (at [`crate::DECOMPOSITION_RESOLUTION`]):
    /// follows concavities, so stones settle on the real surfaces to within about a millimetre;
    /// about 50 ms per scanned stone to build (once per process,
    /// [`crate::prepare_colliders`] builds them in parallel) and about three times the CPU of
    /// hulls in the checks.
    ConvexDecomposition,
}

/// How the solver enforces Coulomb friction (|friction force| ≤ μ · normal force) in a contact
/// manifold (the up to four contact points between two colliders on one contact plane).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FrictionModel {
    /// One Coulomb friction cone at the manifold's centre, bounded by μ times the manifold's
    /// total normal force, plus a twist constraint about the normal (rapier's `Simplified`).
    ///
    /// This is the default because it is the one that reproduces Coulomb's law in rapier 0.36.1:
    /// a box on a slope with μ = 0.6 sticks at 30.5° and slides at 31.5° (atan 0.6 = 30.96°),
    /// and slides at 40° with the exact acceleration g (sin θ − μ cos θ) to four digits.
    #[default]
    Manifold,
    /// One Coulomb friction cone per contact point (rapier's `Coulomb`).
    ///
    /// In rapier 0.36.1 this model delivers only about 0.873 μ, whatever the substeps,
    /// iterations, softness or warm-starting: with μ = 0.6 a box slides from 28° on, at the
    /// acceleration of μ = 0.524. (A likely cause: each point's 2 × 2 friction impulse is solved
    /// in the effective-mass metric and then clipped to the cone in the Euclidean one, which
    /// turns a saturated impulse away from the slip direction.) It is kept for comparison, not
    /// for verdicts.
    PerContact,
}

/// Parameters of the simulation and of the stability verdicts (docs/method.md, design loop step 3
/// and "Global check").
///
/// Units are SI throughout: metres, seconds, kilograms. Gravity points to −z in the world frame.
/// `Default` gives the values of docs/method.md plus the solver settings documented on each field.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicsConfig {
    /// Magnitude of gravity, m/s², pointing to −z (default 1.62, lunar).
    pub gravity: f64,
    /// Coulomb friction coefficient of every contact (default 0.6). Every collider gets this
    /// value, so the combine rule does not matter.
    pub friction: f64,
    /// Restitution coefficient of every contact (default 0: stones do not bounce).
    pub restitution: f64,
    /// Time step, seconds (default 0.01).
    pub dt: f64,
    /// Simulated time of one check, seconds (default 5).
    pub duration: f64,
    /// Density of every stone, kg/m³ (default 2700, limestone/basalt).
    pub density: f64,
    /// How stone meshes become colliders (default [`ColliderMode::ConvexHull`]).
    pub collider: ColliderMode,
    /// How the solver enforces friction (default [`FrictionModel::Manifold`]).
    pub friction_model: FrictionModel,
    /// Local check: the new stone is stable only if its final speed is below this, m/s
    /// (default 1).
    pub local_max_speed: f64,
    /// Local check: the new stone is stable only if its final orientation differs from its
    /// initial one by less than this angle, degrees (default 36).
    pub local_max_rotation_deg: f64,
    /// Local check: the new stone is stable only if its centre of mass moved less than this,
    /// metres, even when it came to rest: it slid or fell off its planned place (default 0.03).
    /// This is cairn's addition to docs/method.md, which judges by speed and rotation only;
    /// `f64::INFINITY` reproduces docs/method.md exactly.
    pub local_max_displacement: f64,
    /// Global check: the structure stands only if every stone's final speed is below this, m/s
    /// (default 0.05).
    pub global_max_speed: f64,
    /// Global check: the structure stands only if every stone's centre of mass moved less than
    /// this, metres (default 0.02).
    pub global_max_displacement: f64,
    /// Solver substeps per time step (rapier's `num_solver_iterations`: each step of `dt` is
    /// split into this many soft-constraint substeps; default 8). Rapier's default of 4 is for
    /// games; stacks of 5–10 stones need more to keep contact penetration and creep small.
    pub solver_substeps: usize,
    /// Projected Gauss–Seidel iterations inside each substep (rapier's
    /// `num_internal_pgs_iterations`, default 2; rapier's own default is 1).
    pub pgs_iterations: usize,
    /// Local check: fixed stones whose bounding box lies farther than this from the new stone's
    /// initial bounding box are left out of the first simulation, metres (default 0.05).
    ///
    /// This is a speed setting only, never a change of verdict: if the new stone's bounding box
    /// ever comes within this margin minus the contact prediction distance of its initial box,
    /// the simulation restarts with a four times larger margin, and finally with every fixed
    /// stone (see [`crate::RapierSettler`]).
    pub neighbourhood_margin: f64,
    /// Global check: how many frames per simulated second are passed to the frame callback
    /// (default 30). The first frame is at time 0, the last at `duration`.
    pub frame_rate_hz: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            gravity: 1.62,
            friction: 0.6,
            restitution: 0.0,
            dt: 0.01,
            duration: 5.0,
            density: 2700.0,
            collider: ColliderMode::ConvexHull,
            friction_model: FrictionModel::Manifold,
            local_max_speed: 1.0,
            local_max_rotation_deg: 36.0,
            local_max_displacement: 0.03,
            global_max_speed: 0.05,
            global_max_displacement: 0.02,
            solver_substeps: 8,
            pgs_iterations: 2,
            neighbourhood_margin: 0.05,
            frame_rate_hz: 30.0,
        }
    }
}

/// The most time steps one check may take: 10⁵ steps, e.g. 1000 s at the default 0.01 s. A
/// local check runs once per drawn stone, so more would stall a plan for days. It bounds a whole
/// check: the global check with formwork simulates two phases of `duration` (in the formwork,
/// then struck), `2 × duration / dt` steps in all ([`PhysicsConfig::validate_phases`]).
pub const MAX_STEPS: usize = 100_000;

/// A field of [`PhysicsConfig`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PhysicsField {
    /// [`PhysicsConfig::gravity`].
    Gravity,
    /// [`PhysicsConfig::friction`].
    Friction,
    /// [`PhysicsConfig::restitution`].
    Restitution,
    /// [`PhysicsConfig::dt`].
    Dt,
    /// [`PhysicsConfig::duration`].
    Duration,
    /// [`PhysicsConfig::density`].
    Density,
    /// [`PhysicsConfig::local_max_speed`].
    LocalMaxSpeed,
    /// [`PhysicsConfig::local_max_rotation_deg`].
    LocalMaxRotationDeg,
    /// [`PhysicsConfig::local_max_displacement`].
    LocalMaxDisplacement,
    /// [`PhysicsConfig::global_max_speed`].
    GlobalMaxSpeed,
    /// [`PhysicsConfig::global_max_displacement`].
    GlobalMaxDisplacement,
    /// [`PhysicsConfig::solver_substeps`].
    SolverSubsteps,
    /// [`PhysicsConfig::pgs_iterations`].
    PgsIterations,
    /// [`PhysicsConfig::neighbourhood_margin`].
    NeighbourhoodMargin,
    /// [`PhysicsConfig::frame_rate_hz`].
    FrameRateHz,
}

impl PhysicsField {
    /// The field's Rust name.
    pub fn rust_name(self) -> &'static str {
        match self {
            PhysicsField::Gravity => "gravity",
            PhysicsField::Friction => "friction",
            PhysicsField::Restitution => "restitution",
            PhysicsField::Dt => "dt",
            PhysicsField::Duration => "duration",
            PhysicsField::Density => "density",
            PhysicsField::LocalMaxSpeed => "local_max_speed",
            PhysicsField::LocalMaxRotationDeg => "local_max_rotation_deg",
            PhysicsField::LocalMaxDisplacement => "local_max_displacement",
            PhysicsField::GlobalMaxSpeed => "global_max_speed",
            PhysicsField::GlobalMaxDisplacement => "global_max_displacement",
            PhysicsField::SolverSubsteps => "solver_substeps",
            PhysicsField::PgsIterations => "pgs_iterations",
            PhysicsField::NeighbourhoodMargin => "neighbourhood_margin",
            PhysicsField::FrameRateHz => "frame_rate_hz",
        }
    }
}

impl std::fmt::Display for PhysicsField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.rust_name())
    }
}

/// A [`PhysicsConfig`] value that cannot drive a simulation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A field that must be a finite number greater than zero is not.
    #[error("physics config: `{field}` must be finite and positive, got {value}")]
    NotPositive {
        /// The field.
        field: PhysicsField,
        /// The offending value.
        value: f64,
    },
    /// A field that must be a finite number of at least zero is not.
    #[error("physics config: `{field}` must be finite and non-negative, got {value}")]
    Negative {
        /// The field.
        field: PhysicsField,
        /// The offending value.
        value: f64,
    },
    /// `solver_substeps` or `pgs_iterations` is zero.
    #[error("physics config: `{field}` must be at least 1")]
    ZeroIterations {
        /// The field.
        field: PhysicsField,
    },
    /// `dt` is longer than `duration`.
    #[error("physics config: `dt` ({dt} s) is longer than `duration` ({duration} s)")]
    StepLongerThanDuration {
        /// The time step, seconds.
        dt: f64,
        /// The duration, seconds.
        duration: f64,
    },
    /// The check's steps, `phases × duration / dt`, are more than [`MAX_STEPS`].
    #[error("physics config: {}", too_many_steps(*.steps, *.phases))]
    TooManySteps {
        /// The steps of the whole check, `phases × duration / dt`.
        steps: f64,
        /// The phases of `duration` the check simulates (2: the global check with formwork).
        phases: usize,
    },
}

/// The message of [`ConfigError::TooManySteps`].
fn too_many_steps(steps: f64, phases: usize) -> String {
    if phases == 1 {
        format!("`duration / dt` is {steps:.0} steps, more than the {MAX_STEPS} allowed")
    } else {
        format!(
            "{phases} phases of `duration` (the global check with formwork: in it, then struck) \
             are {steps:.0} steps of `dt`, more than the {MAX_STEPS} allowed in all"
        )
    }
}

impl ConfigError {
    /// The field to blame.
    pub fn field(&self) -> PhysicsField {
        match self {
            ConfigError::NotPositive { field, .. }
            | ConfigError::Negative { field, .. }
            | ConfigError::ZeroIterations { field } => *field,
            ConfigError::StepLongerThanDuration { .. } => PhysicsField::Dt,
            ConfigError::TooManySteps { .. } => PhysicsField::Duration,
        }
    }
}

impl PhysicsConfig {
    /// Checks that every field can drive a simulation: every length, time, speed and limit
    /// positive (`local_max_displacement` may be infinite), friction and restitution finite and
    /// non-negative, at least one substep and iteration, `dt ≤ duration` and at most
    /// [`MAX_STEPS`] steps.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first offending field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        use PhysicsField as F;
        let positive = [
            (F::Gravity, self.gravity),
            (F::Dt, self.dt),
            (F::Duration, self.duration),
            (F::Density, self.density),
            (F::LocalMaxSpeed, self.local_max_speed),
            (F::LocalMaxRotationDeg, self.local_max_rotation_deg),
            (F::GlobalMaxSpeed, self.global_max_speed),
            (F::GlobalMaxDisplacement, self.global_max_displacement),
            (F::NeighbourhoodMargin, self.neighbourhood_margin),
            (F::FrameRateHz, self.frame_rate_hz),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::NotPositive { field, value });
            }
        }
        let displacement = self.local_max_displacement;
        if displacement.is_nan() || displacement <= 0.0 {
            return Err(ConfigError::NotPositive {
                field: F::LocalMaxDisplacement,
                value: displacement,
            });
        }
        for (field, value) in [(F::Friction, self.friction), (F::Restitution, self.restitution)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigError::Negative { field, value });
            }
        }
        if self.solver_substeps == 0 {
            return Err(ConfigError::ZeroIterations { field: F::SolverSubsteps });
        }
        if self.pgs_iterations == 0 {
            return Err(ConfigError::ZeroIterations { field: F::PgsIterations });
        }
        if self.dt > self.duration {
            return Err(ConfigError::StepLongerThanDuration {
                dt: self.dt,
                duration: self.duration,
            });
        }
        self.validate_steps(1)
    }

    /// [`PhysicsConfig::validate`] for a check of `phases` phases of `duration` each (the global
    /// check with formwork has two): at most [`MAX_STEPS`] steps in all phases together.
    ///
    /// # Errors
    /// As [`PhysicsConfig::validate`]; [`ConfigError::TooManySteps`] when `phases` times the
    /// steps of one phase are more than [`MAX_STEPS`].
    pub fn validate_phases(&self, phases: usize) -> Result<(), ConfigError> {
        self.validate()?;
        self.validate_steps(phases)
    }

    /// Whether `phases` phases of `duration` take at most [`MAX_STEPS`] steps.
    fn validate_steps(&self, phases: usize) -> Result<(), ConfigError> {
        let steps = phases as f64 * (self.duration / self.dt).round();
        if steps > MAX_STEPS as f64 {
            return Err(ConfigError::TooManySteps { steps, phases });
        }
        Ok(())
    }

    /// The number of time steps of one check: `duration / dt`, rounded to the nearest integer.
    pub(crate) fn n_steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_matches_method() {
        let config = PhysicsConfig::default();
        assert_eq!(config.validate(), Ok(()));
        assert_eq!(config.n_steps(), 500);
    }

    #[test]
    fn rejects_zero_dt() {
        let config = PhysicsConfig { dt: 0.0, ..PhysicsConfig::default() };
        assert_eq!(
            config.validate(),
            Err(ConfigError::NotPositive { field: PhysicsField::Dt, value: 0.0 })
        );
    }

    #[test]
    fn rejects_zero_gravity_and_duration_and_too_many_steps() {
        let zero_g = PhysicsConfig { gravity: 0.0, ..PhysicsConfig::default() };
        assert_eq!(zero_g.validate().map_err(|e| e.field()), Err(PhysicsField::Gravity));
        let zero_t = PhysicsConfig { duration: 0.0, ..PhysicsConfig::default() };
        assert_eq!(zero_t.validate().map_err(|e| e.field()), Err(PhysicsField::Duration));
        // 5 s at 1e-9 s would be 5·10⁹ steps.
        let tiny = PhysicsConfig { dt: 1e-9, ..PhysicsConfig::default() };
        assert_eq!(tiny.validate().map_err(|e| e.field()), Err(PhysicsField::Duration));
        // Exactly MAX_STEPS is allowed.
        let most = PhysicsConfig { dt: 5.0 / MAX_STEPS as f64, ..PhysicsConfig::default() };
        assert_eq!(most.validate(), Ok(()));
        let off =
            PhysicsConfig { local_max_displacement: f64::INFINITY, ..PhysicsConfig::default() };
        assert_eq!(off.validate(), Ok(()));
    }

    #[test]
    fn the_step_cap_bounds_both_phases_together() {
        // Half the cap a phase: two phases are exactly the cap; one step more a phase is over.
        let half = PhysicsConfig { dt: 5.0 / (MAX_STEPS / 2) as f64, ..PhysicsConfig::default() };
        assert_eq!(half.validate_phases(2), Ok(()));
        let over =
            PhysicsConfig { dt: 5.0 / (MAX_STEPS / 2 + 1) as f64, ..PhysicsConfig::default() };
        assert_eq!(over.validate(), Ok(()));
        assert_eq!(over.validate_phases(1), Ok(()));
        let err = over.validate_phases(2).expect_err("two phases over the cap");
        assert_eq!(err, ConfigError::TooManySteps { steps: (MAX_STEPS + 2) as f64, phases: 2 });
        assert_eq!(err.field(), PhysicsField::Duration);
        assert!(err.to_string().contains("100002 steps"), "{err}");
        assert!(err.to_string().contains("formwork"), "{err}");
        // The other fields are checked first.
        let bad = PhysicsConfig { gravity: -1.0, ..over };
        assert_eq!(bad.validate_phases(2).map_err(|e| e.field()), Err(PhysicsField::Gravity));
    }
}

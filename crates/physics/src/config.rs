//! Parameters of the rigid-body simulation and of the stability verdicts.

/// How a stone's closed mesh becomes a rapier collider.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ColliderMode {
    /// The convex hull of the mesh vertices: fast and robust; fills concavities, which is what
    /// the paper's stones (convex-ish scans) call for.
    #[default]
    ConvexHull,
    /// A V-HACD decomposition into convex parts: follows concavities, but costs tens to hundreds
    /// of milliseconds per stone and per call (nothing is cached between calls).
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
            global_max_speed: 0.05,
            global_max_displacement: 0.02,
            solver_substeps: 8,
            pgs_iterations: 2,
            neighbourhood_margin: 0.05,
            frame_rate_hz: 30.0,
        }
    }
}

/// A [`PhysicsConfig`] value that cannot drive a simulation.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A field that must be a finite number greater than zero is not.
    #[error("physics config: `{field}` must be finite and positive, got {value}")]
    NotPositive {
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A field that must be a finite number of at least zero is not.
    #[error("physics config: `{field}` must be finite and non-negative, got {value}")]
    Negative {
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: f64,
    },
    /// `solver_substeps` or `pgs_iterations` is zero.
    #[error("physics config: `{field}` must be at least 1")]
    ZeroIterations {
        /// The field's name.
        field: &'static str,
    },
}

impl PhysicsConfig {
    /// Checks that every field can drive a simulation.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first offending field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = [
            ("dt", self.dt),
            ("density", self.density),
            ("local_max_speed", self.local_max_speed),
            ("local_max_rotation_deg", self.local_max_rotation_deg),
            ("global_max_speed", self.global_max_speed),
            ("global_max_displacement", self.global_max_displacement),
            ("neighbourhood_margin", self.neighbourhood_margin),
            ("frame_rate_hz", self.frame_rate_hz),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::NotPositive { field, value });
            }
        }
        let non_negative = [
            ("gravity", self.gravity),
            ("friction", self.friction),
            ("restitution", self.restitution),
            ("duration", self.duration),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigError::Negative { field, value });
            }
        }
        if self.solver_substeps == 0 {
            return Err(ConfigError::ZeroIterations { field: "solver_substeps" });
        }
        if self.pgs_iterations == 0 {
            return Err(ConfigError::ZeroIterations { field: "pgs_iterations" });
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
        assert_eq!(config.validate(), Err(ConfigError::NotPositive { field: "dt", value: 0.0 }));
    }
}

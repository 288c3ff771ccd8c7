//! End-to-end tests of the `cairn` binary. One binary, one module per area.

// A temp-dir harness that runs the built `cairn` binary.
mod util;

// `cairn plan` on small walls: the layout is reloaded and checked independently.
mod plan_wall;

// Bad input: every error is one clear line, a non-zero exit and no panic.
mod bad_input;

// run.mcap of real runs, read back, and of a killed run.
mod run_log;

// The configs shipped in assets/ plan from the stone stocks shipped beside them.
mod shipped_configs;

// `formwork = true`: the global check in the formwork and after striking it.
mod formwork;

// Small triangular arches close on their centering, checked on the real meshes.
mod small_arches;

// `quarters = 4`: the whole dome, the planned quarter and its mirror images.
mod whole_dome;

// structure.glb and structure.png of real runs.
mod blueprint;
// Partial blueprints, `cairn plan --resume`, Ctrl-C and the output folder's lock.
mod resume;

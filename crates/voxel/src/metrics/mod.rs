//! The all-positions placement metrics of docs/method.md.
#[cfg(test)]
pub(crate) mod brute_force;
pub(crate) mod column_sums;
pub(crate) mod feasible_candidates;
pub(crate) mod metric_inputs;
pub(crate) mod metric_maps;
pub(crate) mod metrics_at;

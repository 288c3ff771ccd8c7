//! Loading the stone stock for a command, with its warnings.
//!
//! Every warning goes to stderr, `--quiet` or not: a skipped, repaired or odd-sized stone is
//! about the result, not progress.

use std::path::Path;

use anyhow::Context;
use cairn_planner::{LoadProblem, SizeLimits, StockSource, Stone, StoneLoadError, load_stock};

/// Where the stock's unit scale was given, for the hint that names how to change it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScaleSource {
    /// `--stones … --scale`.
    Flag,
    /// `scale` in the config's `[stock]` table.
    Config,
}

impl ScaleSource {
    /// "try --scale 0.01" or "try `scale = 0.01` in \[stock\]".
    fn hint(self, scale: f64) -> String {
        match self {
            ScaleSource::Flag => format!("try --scale {scale}"),
            ScaleSource::Config => format!("try `scale = {scale}` in [stock]"),
        }
    }
}

/// Loads every stone matching `pattern` (a folder or a glob) at `scale`. Bad stones are reported
/// on stderr and skipped, or with `strict` make the whole load fail. With `limits`, stones too
/// large for the structure or too small for its voxel are refused the same way, with a hint at
/// the unit scale; when no stone is left the load fails with that hint. Stones far from the
/// stock's median size are warned about, and meshes that loaded after welding their seams.
pub fn load_stones(
    pattern: &Path,
    scale: f64,
    strict: bool,
    limits: Option<&SizeLimits>,
    scale_source: ScaleSource,
) -> anyhow::Result<Vec<Stone>> {
    let source = StockSource { pattern: pattern.to_string_lossy().into_owned(), scale };
    let mut loaded = load_stock(&source)
        .with_context(|| format!("loading stones from {}", pattern.display()))?;
    let loaded_count = loaded.stones.len();
    let refused = limits.map_or(0, |limits| loaded.refuse_misfits(limits));
    if let Some(limits) = limits.filter(|_| loaded.stones.is_empty() && refused > 0) {
        anyhow::bail!(no_stone_fits(pattern, &loaded.rejected, loaded_count, limits, scale_source));
    }
    if strict {
        let hint = loaded.rejected.first().map(|first| with_hint("", scale_source, Some(first)));
        let repaired = loaded.repaired.clone();
        let stones = loaded
            .into_strict()
            .map_err(|err| anyhow::anyhow!("{err}{}", hint.unwrap_or_default()))
            .with_context(|| format!("loading stones from {} (--strict)", pattern.display()))?;
        for repair in &repaired {
            warn(&repair.to_string());
        }
        return Ok(stones);
    }
    for rejected in &loaded.rejected {
        let text = with_hint(&rejected.to_string(), scale_source, Some(rejected));
        warn(&format!("skipping {text}"));
    }
    for repair in &loaded.repaired {
        warn(&repair.to_string());
    }
    for outlier in loaded.size_outliers() {
        warn(&outlier.to_string());
    }
    if loaded.stones.is_empty() {
        anyhow::bail!(
            "{}: no usable stone ({} rejected)",
            pattern.display(),
            loaded.rejected.len()
        );
    }
    Ok(loaded.stones)
}

/// A rejection's message with the unit-scale hint appended when its problem is a size with a
/// suggested scale (`rejected`), or when the message is one (`None`: only the text is known).
fn with_hint(text: &str, scale_source: ScaleSource, rejected: Option<&StoneLoadError>) -> String {
    let suggested = rejected.and_then(|r| match &r.problem {
        LoadProblem::Size(problem) => problem.suggested_scale(),
        _ => None,
    });
    match suggested {
        Some(scale) => format!("{text} {}", scale_source.hint(scale)),
        None => text.to_string(),
    }
}

/// The one-line error when every loaded stone was refused for its size: how many, the median
/// stone's problem and the hint.
fn no_stone_fits(
    pattern: &Path,
    rejected: &[StoneLoadError],
    loaded: usize,
    limits: &SizeLimits,
    scale_source: ScaleSource,
) -> String {
    let mut sized: Vec<&cairn_planner::SizeProblem> = rejected
        .iter()
        .filter_map(|r| match &r.problem {
            LoadProblem::Size(problem) => Some(problem),
            _ => None,
        })
        .collect();
    let size_of = |p: &cairn_planner::SizeProblem| match p {
        cairn_planner::SizeProblem::TooLarge { size, .. }
        | cairn_planner::SizeProblem::TooSmall { size, .. } => *size,
    };
    sized.sort_by(|a, b| size_of(a).total_cmp(&size_of(b)));
    let (smallest, largest) =
        (sized.first().map_or(0.0, |p| size_of(p)), sized.last().map_or(0.0, |p| size_of(p)));
    let Some(median) = sized.get(sized.len() / 2) else {
        return format!("{}: no stone fits the {}", pattern.display(), limits.kind);
    };
    let hint = median.suggested_scale().map(|s| format!(" {}", scale_source.hint(s)));
    format!(
        "{}: no stone fits the {} (voxel {} m): all {loaded} stones that loaded are {:.3}–{:.3} m \
         across; the median one: {median}{}",
        pattern.display(),
        limits.kind,
        limits.voxel_size,
        smallest,
        largest,
        hint.unwrap_or_default()
    )
}

/// A warning on stderr, shown with `--quiet` too.
#[allow(clippy::print_stderr, reason = "warnings of the CLI")]
fn warn(text: &str) {
    eprintln!("warning: {text}");
}

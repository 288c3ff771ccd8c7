//! Loading the stone stock for a command, with its warnings.

use std::path::Path;

use anyhow::Context;
use cairn_planner::{StockSource, Stone, load_stock};

/// Loads every stone matching `pattern` (a folder or a glob) at `scale`. Bad stones are reported on
/// stderr and skipped, or with `strict` make the whole load fail.
pub fn load_stones(
    pattern: &Path,
    scale: f64,
    strict: bool,
    quiet: bool,
) -> anyhow::Result<Vec<Stone>> {
    let source = StockSource { pattern: pattern.to_string_lossy().into_owned(), scale };
    let loaded = load_stock(&source)
        .with_context(|| format!("loading stones from {}", pattern.display()))?;
    if strict {
        return loaded
            .into_strict()
            .with_context(|| format!("loading stones from {} (--strict)", pattern.display()));
    }
    if !quiet {
        for rejected in &loaded.rejected {
            #[allow(clippy::print_stderr, reason = "warnings of the CLI")]
            {
                eprintln!("warning: skipping {rejected}");
            }
        }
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

//! `cairn stones generate`: write a synthetic stone stock as binary PLY files.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use cairn_planner::{GeneratorParams, Stone, StoneId, generate_stones, write_ply_binary};

/// Arguments of `cairn stones generate`.
#[derive(Debug, Clone, clap::Args)]
pub struct GenerateArgs {
    /// Number of stones to generate.
    #[arg(long, default_value_t = 150)]
    pub count: usize,
    /// Seed of the random generator (the same seed gives the same stones).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Folder to write `stone_000.ply`, `stone_001.ply`, ... into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Lower bound of each stone's largest dimension, metres.
    #[arg(long, default_value_t = 0.05)]
    pub min_size: f64,
    /// Upper bound of each stone's largest dimension, metres.
    #[arg(long, default_value_t = 0.4)]
    pub max_size: f64,
}

/// Generates the stones of `args` and writes them as binary PLY files (metres, each in its
/// canonical frame) into `args.out`, overwriting files of the same name. Unless `quiet`, prints a
/// one-line summary to stdout.
///
/// # Errors
/// Invalid parameters, or a folder or file that cannot be written (the message names it).
pub fn run_generate(args: &GenerateArgs, quiet: bool) -> anyhow::Result<()> {
    let params = GeneratorParams {
        count: args.count,
        seed: args.seed,
        min_size: args.min_size,
        max_size: args.max_size,
        ..GeneratorParams::default()
    };
    let meshes = generate_stones(&params).context("generating stones")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the output folder {}", args.out.display()))?;
    let width = args.count.saturating_sub(1).to_string().len().max(3);
    let mut volume = 0.0;
    let mut largest = Vec::with_capacity(meshes.len());
    for (k, mesh) in meshes.into_iter().enumerate() {
        let path = args.out.join(format!("stone_{k:0width$}.ply"));
        write_ply_binary(&path, &mesh).with_context(|| format!("writing {}", path.display()))?;
        if !quiet {
            let stone = Stone::from_mesh(StoneId(k as u32), String::new(), path, 1.0, mesh)
                .with_context(|| format!("measuring generated stone {k}"))?;
            volume += stone.volume();
            largest.push(stone.dimensions().x);
        }
    }
    if !quiet && !largest.is_empty() {
        largest.sort_by(f64::total_cmp);
        let median = largest[largest.len() / 2];
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "wrote {} stones to {} (seed {}): total volume {:.4} m³, largest dimension \
             {:.3}/{:.3}/{:.3} m (min/median/max)",
            largest.len(),
            args.out.display(),
            args.seed,
            volume,
            largest[0],
            median,
            largest[largest.len() - 1],
        )
        .context("writing to stdout")?;
    }
    Ok(())
}

//! Generates cairn's committed synthetic stone stock.
//!
//! ```text
//! cargo run -p cairn-planner --example generate_stock -- [OUT_DIR] [COUNT] [SEED]
//! ```
//!
//! Defaults: `assets/stones/generated` of the workspace, 150 stones, seed 1, and the other
//! [`GeneratorParams`] defaults. Writes `stone_000.ply`, ... (binary PLY, metres, canonical frame)
//! and prints the stock's statistics.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use cairn_planner::{GeneratorParams, Stone, StoneId, generate_stones, write_ply_binary};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            let _ = writeln!(std::io::stderr(), "error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let out = args.next().map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/stones/generated"),
        PathBuf::from,
    );
    let mut params = GeneratorParams::default();
    if let Some(count) = args.next() {
        params.count = count.parse().map_err(|e| format!("COUNT {count:?}: {e}"))?;
    }
    if let Some(seed) = args.next() {
        params.seed = seed.parse().map_err(|e| format!("SEED {seed:?}: {e}"))?;
    }
    let meshes = generate_stones(&params).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&out).map_err(|e| format!("creating {}: {e}", out.display()))?;
    let mut largest = Vec::new();
    let mut smallest = Vec::new();
    let mut volumes = Vec::new();
    for (k, mesh) in meshes.into_iter().enumerate() {
        let path = out.join(format!("stone_{k:03}.ply"));
        write_ply_binary(&path, &mesh).map_err(|e| format!("writing {}: {e}", path.display()))?;
        let stone = Stone::from_mesh(StoneId(k as u32), String::new(), path, 1.0, mesh)
            .map_err(|e| format!("stone {k}: {e}"))?;
        let d = stone.dimensions();
        largest.push(d.x);
        smallest.push(d.z);
        volumes.push(stone.volume());
    }
    let total: f64 = volumes.iter().sum();
    let mut stdout = std::io::stdout().lock();
    let mut line = |s: String| writeln!(stdout, "{s}").map_err(|e| e.to_string());
    line(format!("{:?}", params))?;
    line(format!("wrote {} stones to {}", volumes.len(), out.display()))?;
    line(format!("total volume {total:.4} m³"))?;
    for (name, values, unit, factor) in [
        ("largest dimension", &mut largest, "m", 1.0),
        ("smallest dimension", &mut smallest, "m", 1.0),
        ("volume", &mut volumes, "cm³", 1e6),
    ] {
        values.sort_by(f64::total_cmp);
        if let (Some(min), Some(max)) = (values.first(), values.last()) {
            let median = values[values.len() / 2];
            line(format!(
                "{name}: min {:.3}, median {:.3}, max {:.3} {unit}",
                min * factor,
                median * factor,
                max * factor
            ))?;
        }
    }
    Ok(())
}

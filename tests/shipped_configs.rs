//! The configs in `assets/` plan from the stocks shipped beside them, cut short to two stones.

use std::path::Path;

use crate::util::{TestDir, assert_success};

/// The shipped configs, the stock folder each names (under `assets/`) and its unit scale.
const CONFIGS: [(&str, &str, f64); 8] = [
    ("wall.toml", "stones/limestone-132", 0.01),
    ("wall-standing.toml", "stones/limestone-132", 0.01),
    ("arch-round.toml", "stones/generated", 1.0),
    ("arch-tri50.toml", "stones/generated", 1.0),
    ("arch-tri60.toml", "stones/generated", 1.0),
    ("arch-tri70.toml", "stones/generated", 1.0),
    ("dome-quarter.toml", "stones/generated", 1.0),
    ("dome.toml", "stones/generated", 1.0),
];

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).expect("reading json");
    serde_json::from_str(&text).expect("valid json")
}

#[test]
fn shipped_configs_plan_from_the_shipped_stocks() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets");
    for (name, stock, scale) in CONFIGS {
        let text = std::fs::read_to_string(assets.join(name)).expect("reading a shipped config");
        // Each config names its stock relative to itself, and the folder is in the repository.
        let line = format!("path = \"{stock}\"");
        let stock_line = text.lines().find(|l| l.starts_with("path = ")).expect("a stock path");
        assert!(stock_line.starts_with(&line), "{name}: {stock_line}");
        assert!(assets.join(stock).is_dir(), "{name}: {stock} is missing");
        // The same config in a temporary folder: the stock by absolute path, two stones at most.
        let absolute = assets.join(stock).canonicalize().expect("stock path");
        let mut edited = String::new();
        for l in text.lines() {
            if l.starts_with("path = ") {
                edited.push_str(&format!("path = {:?}\n", absolute.display().to_string()));
            } else if !l.starts_with("max_stones") {
                edited.push_str(l);
                edited.push('\n');
                if l == "[planner]" {
                    edited.push_str("max_stones = 2\n");
                }
            }
        }
        let dir = TestDir::new();
        dir.write(name, edited);
        assert_success(&dir.cairn(&["plan", name, "--quiet", "--out", "out"]));
        // The blueprint passes the exact validator at 1 mm.
        assert_success(&dir.cairn(&["check", "out/layout.json", "--tolerance", "0.001"]));
        let layout = read_json(&dir.path().join("out/layout.json"));
        // The whole dome is two planned stones and their three images each.
        let placed = if name == "dome.toml" { 8 } else { 2 };
        assert_eq!(layout["summary"]["placed"].as_u64(), Some(placed), "{name}");
        for stone in layout["stones"].as_array().expect("stones") {
            assert_eq!(stone["scale"].as_f64(), Some(scale), "{name}");
            let mesh = stone["mesh"].as_str().expect("mesh");
            assert!(Path::new(mesh).starts_with(&absolute), "{name}: {mesh}");
        }
    }
}

use nalgebra::{Isometry3, Point3, Vector3};
use cairn_physics::{PhysicsConfig, RapierSettler, settle_structure};
use cairn_planner::{Ground, PlacedStone, Settler, Stone};
use crate::util::{arch_voussoirs, box_stone, place_box, pose, stone};
#[test]
fn scratch_numbers() {
    let g = Ground { plane_z: Some(0.0), meshes: Vec::new() };
    let s = box_stone(0, Vector3::new(0.25, 0.15, 0.08));
    let v = RapierSettler::default().settle_one(&g, &[], place_box(&s, Point3::new(0.1, -0.2, 0.0))).unwrap();
    eprintln!("NUM flat: {v:?}");
    for f in [0.2, 0.6] {
        let boxes: Vec<Stone> = (0..3).map(|i| box_stone(i, Vector3::new(0.3, 0.15, 0.1))).collect();
        let placed: Vec<PlacedStone<'_>> = boxes.iter().enumerate().map(|(i, b)| place_box(b, Point3::new(0.3 * f * i as f64, 0.0, 0.1 * i as f64))).collect();
        let r = settle_structure(&g, &placed, &PhysicsConfig::default(), &mut |_| {}).unwrap();
        for s in &r.stones { eprintln!("NUM corbel {f}: {} speed {:.2e} disp {:.2e} rot {:.2}", s.index, s.final_speed, s.displacement, s.rotation_deg); }
    }
    for missing in [vec![], vec![5usize]] {
        let stones: Vec<Stone> = arch_voussoirs(12, 0.4, 0.55, 0.2).into_iter().enumerate().map(|(k, m)| stone(k as u32, m)).collect();
        let placed: Vec<PlacedStone<'_>> = stones.iter().enumerate().filter(|(k, _)| !missing.contains(k)).map(|(_, s)| PlacedStone { stone: s, pose: pose(s, Isometry3::identity()) }).collect();
        let r = settle_structure(&g, &placed, &PhysicsConfig::default(), &mut |_| {}).unwrap();
        let maxd = r.stones.iter().map(|s| s.displacement).fold(0.0, f64::max);
        let maxs = r.stones.iter().map(|s| s.final_speed).fold(0.0, f64::max);
        eprintln!("NUM arch missing {missing:?}: stands {} max disp {maxd:.2e} max speed {maxs:.2e}", r.stands);
    }
}

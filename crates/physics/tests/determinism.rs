use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use cairn_physics::{PhysicsConfig, RapierSettler, settle_structure};
use cairn_planner::{Ground, Settler, Stone};

use crate::util::{box_stone, place_box};

/// Every float of a local verdict and a global report of a small corbel, as bits.
fn run_layout() -> Vec<u64> {
    let boxes: Vec<Stone> = (0..4).map(|i| box_stone(i, Vector3::new(0.3, 0.15, 0.1))).collect();
    let placed: Vec<_> = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| place_box(b, Point3::new(0.07 * i as f64, 0.01 * i as f64, 0.1 * i as f64)))
        .collect();
    let ground = Ground::plane(0.0);
    let config = PhysicsConfig { duration: 2.0, ..PhysicsConfig::default() };
    let verdict = RapierSettler { config: config.clone() }
        .settle_one(&ground, &placed[..3], placed[3])
        .expect("a verdict");
    let report = settle_structure(&ground, &placed, &config, &mut |_| {}).expect("a report");
    let mut bits = vec![
        verdict.final_speed.to_bits(),
        verdict.rotation_deg.to_bits(),
        verdict.displacement.to_bits(),
    ];
    bits.extend(verdict.settled_pose.to_homogeneous().iter().map(|x| x.to_bits()));
    for s in &report.stones {
        bits.extend([s.final_speed.to_bits(), s.displacement.to_bits(), s.rotation_deg.to_bits()]);
        bits.extend(s.settled_pose.to_homogeneous().iter().map(|x| x.to_bits()));
    }
    bits
}

#[test]
fn same_layout_twice_is_bit_identical() {
    assert_eq!(run_layout(), run_layout());
}

#[test]
fn one_and_two_thread_pools_are_bit_identical() {
    let in_pool = |n_threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n_threads).build().expect("a pool");
        // Several concurrent runs, so that the 2-thread pool really interleaves them.
        pool.install(|| (0..3).into_par_iter().map(|_| run_layout()).collect::<Vec<_>>())
    };
    let one = in_pool(1);
    let two = in_pool(2);
    assert_eq!(one, two);
    assert!(one.windows(2).all(|w| w[0] == w[1]));
}

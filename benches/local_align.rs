//! Frame-to-frame odometry (phase correlation) per pair of consecutive 512×512
//! frames of a procedural flight with two right-angle turns: the common-ground
//! choice among the whole-frame surface's strongest peaks (the default) against
//! the highest peak alone (`candidates: 1`, judged by its whole-frame PSR: the
//! correlation before the choice), in the same run on the same pairs.
//!
//! ```text
//! cargo bench --bench local_align
//! ```

#[path = "../tests/support/online_common.rs"]
mod common;
#[path = "../tests/support/inputs.rs"]
mod inputs;

use common::*;
use embedmatch_core::camera::{render_frame, Camera, Intrinsics, Pose, Supersample};
use embedmatch_core::geom::Point;
use embedmatch_core::stats::median;
use embedmatch_online::slam::{LocalAlign, PhaseCorrelation, PhaseCorrelationConfig, PoseFrame};
use embedmatch_online::FrameInput;
use std::time::Instant;

const FRAME_SIDE_PX: u32 = 512;
const STEP_M: f64 = 20.0;
const REPEATS: usize = 3;
/// Rectified at the flight's GSD: 64 m frames on 512 px.
const RECTIFY_GSD_M: f64 = 0.125;

fn main() {
    let fx = SceneFixture::new(5);
    let intr = Intrinsics::from_hfov(FRAME_SIDE_PX, FRAME_SIDE_PX, FRAME_HFOV_DEG).unwrap();
    // East, then south, then west: 20 pairs, two of them across a turn.
    let mut track = vec![(60.0, 60.0, 90.0)];
    for (n, de, ds, heading) in [
        (8, STEP_M, 0.0, 90.0),
        (6, 0.0, STEP_M, 180.0),
        (6, -STEP_M, 0.0, 270.0),
    ] {
        for _ in 0..n {
            let &(e, s, _) = track.last().unwrap();
            track.push((e + de, s + ds, heading));
        }
    }
    let frames: Vec<(Point, PoseFrame)> = track
        .iter()
        .map(|&(e, s, heading)| {
            let pose = Pose {
                position: fx.at(e, s),
                altitude_m: ALTITUDE_M,
                heading_deg: heading,
                pitch_deg: 3.0,
                roll_deg: -2.0,
            };
            let cam = Camera::new(intr, pose).unwrap();
            let f = render_frame(&fx.autumn, &cam, Supersample::Auto).unwrap();
            let input = FrameInput {
                rgb: f.rgb,
                valid: Some(f.valid),
            };
            let frame = PoseFrame::new(input, pose, intr, Some(RECTIFY_GSD_M)).unwrap();
            (pose.position, frame)
        })
        .collect();
    println!(
        "{} pairs of {FRAME_SIDE_PX}×{FRAME_SIDE_PX} px frames, steps of {STEP_M} m, {} threads",
        frames.len() - 1,
        rayon::current_num_threads()
    );
    println!("| odometry | median ms per pair | slowest ms | steps > 2 m off | refused |");
    println!("|---|---|---|---|---|");
    let configs = [
        (
            "common-ground choice of 4 peaks (default)",
            PhaseCorrelationConfig::default(),
        ),
        (
            "highest whole-frame peak alone",
            PhaseCorrelationConfig {
                candidates: 1,
                min_confirmed_psr: None,
                ..Default::default()
            },
        ),
    ];
    let mut medians = Vec::new();
    for (name, config) in configs {
        let mut pc = PhaseCorrelation::new(config).unwrap();
        let (mut times, mut wrong, mut refused) = (Vec::new(), 0, 0);
        for pair in frames.windows(2) {
            let (ta, a) = &pair[0];
            let (tb, b) = &pair[1];
            let mut per_pair = Vec::new();
            let mut result = None;
            for _ in 0..REPEATS {
                let t = Instant::now();
                result = Some(pc.relative_motion(a, b));
                per_pair.push(t.elapsed().as_secs_f64() * 1e3);
            }
            times.push(median(&per_pair));
            match result.unwrap() {
                Ok(m) if m.delta.distance(*tb - *ta) > 2.0 => wrong += 1,
                Ok(_) => {}
                Err(_) => refused += 1,
            }
        }
        let slowest = times.iter().copied().fold(0.0, f64::max);
        let med = median(&times);
        medians.push(med);
        println!("| {name} | {med:.1} | {slowest:.1} | {wrong} | {refused} |");
    }
    println!(
        "the choice costs {:.2}× the highest peak alone per pair",
        medians[0] / medians[1]
    );
}

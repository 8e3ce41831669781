//! End to end on a procedural scene: prep the summer map, cut frames from the other
//! season at known truth, embed them with the same embedder, align with the dense
//! search from a perturbed prior, count the fixes near the truth.

use embedmatch_core::align::{align, AlignConfig, Method, Prior};
use embedmatch_core::field::{Provenance, Region};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use embedmatch_online::prep::inputs::{fingerprint, open_mosaic};
use embedmatch_online::prep::{run_prep, PrepJob, PrepOutcome, PrepSettings};
use embedmatch_sim::scene::{Domain, Scene, SceneSpec};
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::time::Duration;

/// The paper's frame: 64 m wide (512 px at 0.125 m), 16 m windows every 4 m.
pub const FRAME_M: f64 = 64.0;
/// Prior error radius the search covers (the paper corrects 30 % of the frame).
pub const EMAX_M: f64 = 20.0;
/// A fix within this distance of the truth counts as a success.
pub const SUCCESS_M: f64 = 2.0;

pub struct SceneRun {
    pub frames: usize,
    pub successes: usize,
    /// Error of every fix, metres.
    pub errors_m: Vec<f64>,
}

impl SceneRun {
    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.frames.max(1) as f64
    }
}

/// Writes the `domain` rendering of `scene` as a GeoTIFF.
pub fn write_scene(scene: &Scene, domain: Domain, path: &Path) {
    scene
        .write_geotiff(domain, path, &mut |_, _| {}, None)
        .unwrap();
}

/// Preps `map` (a scene GeoTIFF) into the region `out` with `embedder`.
pub fn prep_scene(
    map: &Path,
    out: &Path,
    embedder: &dyn Embedder,
    settings: &PrepSettings,
) -> (PrepOutcome, Region) {
    let inputs = [map.to_path_buf()];
    let mosaic = open_mosaic(&inputs, None, None).unwrap();
    let job = PrepJob {
        mosaic: &mosaic,
        embedder,
        settings: settings.clone(),
        sources: fingerprint(&inputs).unwrap(),
        provenance: Provenance {
            tool: "prep-scene-test".into(),
            tool_version: "0".into(),
            command: vec![],
            settings: serde_json::Map::new(),
        },
        out_dir: out.to_path_buf(),
        resume: false,
        windows_per_call: None,
        shard: None,
        band_delay: Duration::ZERO,
    };
    let prep = run_prep(&job, &|_| {}).unwrap();
    (prep, Region::open(out).unwrap())
}

/// Aligns `frames` frames cut from `frame_domain` of `scene` against `region`.
pub fn align_frames(
    scene: &Scene,
    region: &Region,
    embedder: &dyn Embedder,
    settings: &PrepSettings,
    frame_domain: Domain,
    frames: usize,
    seed: u64,
) -> SceneRun {
    let offsets = square_layout(FRAME_M, settings.window_m, settings.stride_m).unwrap();
    let spec: &SceneSpec = scene.spec();
    let gsd = settings.gsd_m;
    let side_px = (FRAME_M / gsd).round() as u32;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    // Frames whose whole e_max neighbourhood lies inside the map.
    let margin = 0.5 * FRAME_M + EMAX_M + settings.window_m;
    let (x0, y0) = (spec.top_left.x + margin, spec.top_left.y - margin);
    let (x1, y1) = (
        spec.top_left.x + spec.width_m - margin,
        spec.top_left.y - spec.height_m + margin,
    );
    let config = AlignConfig::default();
    let mut errors = Vec::with_capacity(frames);
    for _ in 0..frames {
        let truth = Point::new(rng.random_range(x0..x1), rng.random_range(y1..y0));
        let top_left = Point::new(truth.x - 0.5 * FRAME_M, truth.y + 0.5 * FRAME_M);
        let rgb = scene
            .render_window(frame_domain, top_left, gsd, side_px, side_px)
            .unwrap();
        let image = NorthUpImage {
            rgb,
            gsd_m: gsd,
            valid: None,
        };
        let windows = WindowSpec {
            side_m: settings.window_m,
            centres_m: offsets
                .iter()
                .map(|o| [0.5 * FRAME_M + o.x, 0.5 * FRAME_M - o.y])
                .collect(),
        };
        let vectors = embedder.embed_windows(&image, &windows).unwrap();
        let dims = embedder.identity().dims;
        let mut set = WindowSet::new(dims);
        for (o, v) in offsets.iter().zip(vectors.chunks_exact(dims)) {
            set.push(*o, v).unwrap();
        }
        let angle = rng.random_range(0.0..std::f64::consts::TAU);
        let dist = EMAX_M * 0.6 * rng.random_range(0.0f64..1.0).sqrt();
        let prior = Prior {
            position: Point::new(truth.x + dist * angle.cos(), truth.y + dist * angle.sin()),
            emax_m: EMAX_M,
        };
        let mea = Mea::new(region, &set);
        let fix = align(&mea, Method::Search, Some(prior), &config).unwrap();
        errors.push(fix.position.distance(truth));
    }
    SceneRun {
        frames,
        successes: errors.iter().filter(|e| **e <= SUCCESS_M).count(),
        errors_m: errors,
    }
}

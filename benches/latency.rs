//! Flight-time latency per stage for a 512×512 frame with each available embedder
//! (load once, rectify, embed, align), and the paper's way of computing MEA in the
//! same run: embedding the satellite windows under the frame at every evaluation
//! instead of reading the precomputed field.
//!
//! ```text
//! cargo bench --bench latency
//! ```

#[path = "../tests/support/online_common.rs"]
mod common;
#[path = "../tests/support/inputs.rs"]
mod inputs;

use common::*;
use embedmatch_core::align::Method;
use embedmatch_core::camera::{render_frame, Camera, Intrinsics, Pose, Supersample};
use embedmatch_core::stats::median;
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use embedmatch_online::{
    AlignRequest, Aligner, AlignerSettings, EmbedderOptions, FrameInput, Lens, OnlineFix,
    PriorInput, RefineSpec,
};
use embedmatch_sim::scene::Domain;
use std::time::Instant;

const FRAME_SIDE_PX: u32 = 512;
const REPEATS: usize = 10;
const PAPER_EVAL_REPEATS: usize = 5;
/// A CLIP frame takes seconds on the CPU.
const CLIP_REPEATS: usize = 3;

/// Median per-stage times of repeated alignments of one frame, milliseconds.
struct Stages {
    rectify: f64,
    embed: f64,
    align: f64,
    total: f64,
}

fn stages(r: &[OnlineFix]) -> Stages {
    let m = |g: fn(&OnlineFix) -> f64| median(&r.iter().map(g).collect::<Vec<_>>());
    Stages {
        rectify: m(|x| x.timings.rectify_ms),
        embed: m(|x| x.timings.embed_ms),
        align: m(|x| x.timings.align_ms),
        total: m(|x| x.timings.total_ms),
    }
}

/// One table row: name, the stage medians, MEA evaluations, and a last column.
fn print_row(name: &str, s: &Stages, evaluations: usize, last: &str) {
    println!(
        "| {name} | {:.1} | {:.1} | {:.2} | {:.1} | {evaluations} | {last} |",
        s.rectify, s.embed, s.align, s.total
    );
}

fn main() {
    if !inputs::effnet_weights().is_file() {
        eprintln!("latency bench: no EfficientNet-Lite0 weights (run tools/fetch-weights.sh)");
        std::process::exit(1);
    }
    let effnet = load_effnet();
    let fx = SceneFixture::new(5);
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_summer_region(&effnet, &dir.path().join("r"), |_, _| true);
    let t = Instant::now();
    let options = EmbedderOptions {
        weights: weights_path(),
        ..Default::default()
    };
    let aligner = Aligner::open(&region, &options, AlignerSettings::default()).unwrap();
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let intr = Intrinsics::from_hfov(FRAME_SIDE_PX, FRAME_SIDE_PX, FRAME_HFOV_DEG).unwrap();
    let truth = Pose {
        position: fx.at(160.0, 160.0),
        altitude_m: ALTITUDE_M,
        heading_deg: 37.0,
        pitch_deg: 6.0,
        roll_deg: -4.0,
    };
    let cam = Camera::new(intr, truth).unwrap();
    let f = render_frame(&fx.autumn, &cam, Supersample::Auto).unwrap();
    let frame = FrameInput {
        rgb: f.rgb,
        valid: Some(f.valid),
    };
    let prior = truth.position + embedmatch_core::geom::Point::new(13.0, -14.0);
    let req = |method| AlignRequest {
        lens: Lens::HfovDeg(FRAME_HFOV_DEG),
        prior: PriorInput::MapXy(prior),
        altitude_m: ALTITUDE_M,
        heading_deg: truth.heading_deg,
        pitch_deg: truth.pitch_deg,
        roll_deg: truth.roll_deg,
        emax_m: 30.0,
        method,
        refine: RefineSpec::default(),
    };
    println!(
        "embedder {} ({} dims), frame {FRAME_SIDE_PX}×{FRAME_SIDE_PX} px, {} threads",
        effnet.identity().name,
        effnet.identity().dims,
        rayon::current_num_threads()
    );
    println!("load once (field + model): {load_ms:.1} ms");
    println!("field of 16 m windows (the paper's proportions):");
    println!("| method | rectify ms | embed ms | align ms | frame to fix ms | MEA evaluations | error m |");
    println!("|---|---|---|---|---|---|---|");
    let mut paper_evals = 0;
    let mut field_eval_ms = 0.0;
    for method in [Method::Search, Method::Paper, Method::Adam] {
        let mut r = Vec::new();
        for _ in 0..REPEATS {
            r.push(aligner.align_frame(&frame, &req(method)).unwrap());
        }
        let st = stages(&r);
        let evals = r[0].evaluations;
        if method == Method::Paper {
            paper_evals = evals;
        }
        if method == Method::Search {
            field_eval_ms = st.align / evals.max(1) as f64;
        }
        let error = r[0].fix.position.distance(truth.position);
        print_row(method.name(), &st, evals, &format!("{error:.2}"));
    }
    // The paper's MEA: at a candidate position, embed the satellite windows under
    // the frame's windows from the map raster, then average the cosines.
    let fixd = aligner.align_frame(&frame, &req(Method::Search)).unwrap();
    let n_windows = fixd.windows;
    let frame_m = 64.0 + WINDOW_M;
    let px = (frame_m / FIELD_GSD_M) as u32;
    let mut per_eval = Vec::new();
    for k in 0..PAPER_EVAL_REPEATS {
        let centre = prior + embedmatch_core::geom::Point::new(k as f64, 0.0);
        let t = Instant::now();
        let tl = centre + embedmatch_core::geom::Point::new(-frame_m / 2.0, frame_m / 2.0);
        let rgb = fx
            .scene
            .render_window(Domain::Summer, tl, FIELD_GSD_M, px, px)
            .unwrap();
        let render_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let image = NorthUpImage {
            rgb,
            gsd_m: FIELD_GSD_M,
            valid: None,
        };
        let step = CELL_M;
        let side = ((64.0 - WINDOW_M) / step) as usize + 1;
        let centres = (0..side * side)
            .map(|i| {
                [
                    WINDOW_M / 2.0 + 8.0 + (i % side) as f64 * step,
                    WINDOW_M / 2.0 + 8.0 + (i / side) as f64 * step,
                ]
            })
            .collect();
        let v = effnet
            .embed_windows(
                &image,
                &WindowSpec {
                    side_m: WINDOW_M,
                    centres_m: centres,
                },
            )
            .unwrap();
        std::hint::black_box(v);
        per_eval.push((t.elapsed().as_secs_f64() * 1e3, render_ms));
    }
    let paper_eval_ms = median(&per_eval.iter().map(|p| p.0).collect::<Vec<_>>());
    println!(
        "paper's MEA (the 13×13 satellite windows under the frame embedded per evaluation, map crop excluded; frame has {n_windows} whole windows): {paper_eval_ms:.1} ms per evaluation; field lookup: {:.4} ms per evaluation; ratio {:.0}×",
        field_eval_ms,
        paper_eval_ms / field_eval_ms.max(1e-9)
    );
    println!(
        "paper optimiser ({paper_evals} evaluations incl. confidence scan): {:.0} ms the paper's way vs {:.2} ms from the field",
        paper_eval_ms * paper_evals as f64,
        field_eval_ms * paper_evals as f64
    );

    // The prep default for this embedder: 8 m windows on the same 4 m lattice,
    // with and without scale refinement.
    let region8 = fx.prep_region(
        Domain::Summer,
        &effnet,
        &dir.path().join("r8"),
        |_, _| true,
        8.0,
        CELL_M,
        FIELD_GSD_M,
    );
    let aligner8 = Aligner::open(&region8, &options, AlignerSettings::default()).unwrap();
    // The same without counting the windows' votes: what the consensus costs.
    let mut no_votes = AlignerSettings::default();
    no_votes.align.search.count_votes = false;
    let aligner8_no_votes = Aligner::open(&region8, &options, no_votes).unwrap();
    println!();
    println!("field of 8 m windows (the prep default for this embedder):");
    println!("| method | rectify ms | embed ms | align ms | frame to fix ms | MEA evaluations | error m |");
    println!("|---|---|---|---|---|---|---|");
    for (name, aligner8, refine) in [
        ("search", &aligner8, RefineSpec::default()),
        (
            "search, window votes not counted",
            &aligner8_no_votes,
            RefineSpec::default(),
        ),
        (
            "search --refine-scale 0.05",
            &aligner8,
            RefineSpec {
                scale: Some(0.05),
                ..Default::default()
            },
        ),
    ] {
        let request = AlignRequest {
            refine,
            ..req(Method::Search)
        };
        let r: Vec<_> = (0..REPEATS)
            .map(|_| aligner8.align_frame(&frame, &request).unwrap())
            .collect();
        let error = r[0].fix.position.distance(truth.position);
        print_row(name, &stages(&r), r[0].evaluations, &format!("{error:.2}"));
    }
    clip_latency(&fx, &frame, &req(Method::Search), dir.path());
}

/// Stands in for CLIP when writing the field: the vectors' values do not change
/// what an alignment step costs, and embedding a whole field with CLIP on the
/// CPU takes minutes (25 windows/s).
struct CheapStandIn {
    identity: embedmatch_embed::EmbedderIdentity,
}

impl Embedder for CheapStandIn {
    fn identity(&self) -> &embedmatch_embed::EmbedderIdentity {
        &self.identity
    }

    fn embed_windows(
        &self,
        _image: &NorthUpImage,
        windows: &WindowSpec,
    ) -> Result<Vec<f32>, embedmatch_embed::EmbedError> {
        let mut mix = Mix(7);
        Ok((0..windows.centres_m.len() * self.identity.dims)
            .map(|_| mix.next_f64() as f32 - 0.5)
            .collect())
    }
}

/// The paper's model: random full-size ViT-B/32 weights (the forward costs the
/// same whatever the values), a field of 16 m windows with its identity, the
/// frame rectified at the prep's per-window GSD. Fix errors mean nothing here.
fn clip_latency(
    fx: &SceneFixture,
    frame: &FrameInput,
    request: &AlignRequest,
    dir: &std::path::Path,
) {
    use embedmatch_embed::clip::random_weights::write_random_weights;
    use embedmatch_embed::clip::{ClipEmbedder, ClipOptions, ClipVisionShape, ComputeDtype};
    use embedmatch_online::prep::embedders::DEFAULT_PER_WINDOW_GSD_M;
    let weights = dir.join("clip-random.safetensors");
    write_random_weights(&weights, &ClipVisionShape::VIT_B32, 7).unwrap();
    let stand_in = CheapStandIn {
        identity: ClipEmbedder::load_vit_b32(&weights, ClipOptions::default())
            .unwrap()
            .identity()
            .clone(),
    };
    let region = fx.prep_summer_region(&stand_in, &dir.join("clip"), |_, _| true);
    let mut dtypes = vec![ComputeDtype::F32];
    if embedmatch_embed::amx::available() {
        dtypes.push(ComputeDtype::Bf16);
    }
    let mut f32_run = None;
    for dtype in dtypes {
        let t = Instant::now();
        let options = ClipOptions {
            dtype,
            ..ClipOptions::default()
        };
        let clip = ClipEmbedder::load_vit_b32(&weights, options).unwrap();
        let model_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let field = embedmatch_online::LoadedField::open(&region).unwrap();
        let mut aligner =
            Aligner::with_embedder(field, Box::new(clip), AlignerSettings::default()).unwrap();
        aligner.set_working_scale(Some(DEFAULT_PER_WINDOW_GSD_M), None);
        let field_ms = t.elapsed().as_secs_f64() * 1e3;
        println!();
        println!(
            "clip-vit-b32 {dtype:?} (random weights; field of 16 m windows, frame rectified at {DEFAULT_PER_WINDOW_GSD_M} m/px): load once {:.0} ms (model {model_ms:.0}, field {field_ms:.1})",
            model_ms + field_ms
        );
        println!("| method | rectify ms | embed ms | align ms | frame to fix ms | MEA evaluations | windows |");
        println!("|---|---|---|---|---|---|---|");
        let r: Vec<_> = (0..CLIP_REPEATS)
            .map(|_| aligner.align_frame(frame, request).unwrap())
            .collect();
        print_row(
            "search",
            &stages(&r),
            r[0].evaluations,
            &r[0].windows.to_string(),
        );
        if dtype == ComputeDtype::F32 {
            f32_run = Some(r);
        }
    }
    let r = f32_run.unwrap();
    // The paper's MEA with its own model (f32): the satellite windows under the
    // frame embedded at every evaluation; one frame's windows cost what one
    // evaluation does.
    let st = stages(&r);
    let embed_ms = st.embed;
    let field_eval_ms = st.align / r[0].evaluations.max(1) as f64;
    println!(
        "paper's MEA with CLIP: about {embed_ms:.0} ms per evaluation (embedding {} satellite windows) against {field_eval_ms:.4} ms from the field: {:.0}×",
        r[0].windows,
        embed_ms / field_eval_ms.max(1e-9)
    );
}

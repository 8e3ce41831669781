//! Seams: the same field as one `.emf` file and cut into a tiled region aligns
//! frames identically — including frames that straddle tile edges and corners —
//! and a frame over a missing tile gets "not available", not a wrong fix.

use embedmatch_core::align::{align, AlignConfig, AlignError, Method, Prior};
use embedmatch_core::field::{
    fill_field, write_region, EmbeddingField, FieldMetadata, FieldWriter, Grid, MmapField, Region,
    StorageDtype,
};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea, WindowSet};
use embedmatch_embed::EmbedderIdentity;
use embedmatch_sim::{FrameNoise, FrameSynth, RandomField};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::Path;

const D: usize = 64;
const CELL_M: f64 = 4.0;
const CELLS: usize = 90;
const TILE_CELLS: usize = 30;
/// The paper's frame: 64 m wide, 16 m windows at a 4 m stride; prior 19.2 m off.
const FRAME_M: f64 = 64.0;
const INIT_ERROR_M: f64 = 0.3 * FRAME_M;
const EMAX_M: f64 = INIT_ERROR_M + CELL_M;
/// Local methods: the global one scans the whole map and adds nothing here.
const METHODS: [Method; 3] = [Method::Paper, Method::Adam, Method::Search];

fn grid() -> Grid {
    let north_west = Point::new(0.0, (CELLS - 1) as f64 * CELL_M);
    Grid::local(north_west, CELL_M, 16.0, [CELLS, CELLS], D)
}

fn meta() -> FieldMetadata {
    FieldMetadata::new(
        grid(),
        EmbedderIdentity {
            name: "synthetic".into(),
            dims: D,
            weights_sha256: String::new(),
            preprocessing: "seams test".into(),
        },
        vec![],
        StorageDtype::F32,
    )
}

/// Tile (tr, tc) of the 3×3 region, in union cells.
fn in_tile(r: usize, c: usize, tile: (usize, usize)) -> bool {
    r / TILE_CELLS == tile.0 && c / TILE_CELLS == tile.1
}

struct Fixture {
    world: RandomField,
    single: MmapField,
    region: Region,
}

fn fixture(dir: &Path, hole: Option<(usize, usize)>) -> Fixture {
    let world = RandomField::new(D, 8.0, 9).unwrap();
    let g = grid();
    let cell = |r: usize, c: usize, out: &mut [f32]| {
        world.eval(g.cell_center(r, c), out);
        hole.is_none_or(|h| !in_tile(r, c, h))
    };
    let w = FieldWriter::create(&dir.join("single.emf"), meta()).unwrap();
    fill_field(&w, cell, &|_| {}).unwrap();
    let single = MmapField::open(&w.finish().unwrap()).unwrap();
    let region_dir = dir.join("region");
    write_region(
        &region_dir,
        &meta(),
        TILE_CELLS,
        |tr, tc| Some((tr, tc)) != hole,
        cell,
        &|_| {},
    )
    .unwrap();
    let region = Region::open(&region_dir).unwrap();
    Fixture {
        world,
        single,
        region,
    }
}

fn frame(world: &RandomField, truth: Point, seed: u64) -> WindowSet {
    let noise = FrameNoise {
        noise_deg: 45.0,
        dropout: 0.1,
        shift: 0.2,
    };
    let synth =
        FrameSynth::new(D, square_layout(FRAME_M, 16.0, 4.0).unwrap(), noise, seed).unwrap();
    let mut rng = StdRng::seed_from_u64(seed);
    synth.frame_of(world, truth, &mut rng).unwrap()
}

/// Truths on tile corners and edges (tile boundaries lie half a cell past the last
/// cell of a tile), plus a prior direction for each.
fn straddling_cases(g: &Grid) -> Vec<(Point, Point)> {
    let edge = |k: usize| (k * TILE_CELLS) as f64 - 0.5;
    let mut truths = Vec::new();
    for (er, ec) in [(1, 1), (1, 2), (2, 1), (2, 2)] {
        let corner = Point::new(
            g.origin_x + edge(ec) * CELL_M,
            g.origin_y - edge(er) * CELL_M,
        );
        truths.push(corner);
        truths.push(corner + Point::new(3.3, -1.7));
        // On a vertical edge, between corners, and on a horizontal one.
        truths.push(corner + Point::new(0.0, 40.0));
        truths.push(corner + Point::new(-40.0, 0.0));
    }
    let mut rng = StdRng::seed_from_u64(4);
    truths
        .into_iter()
        .map(|t| {
            let a = rng.random_range(0.0..std::f64::consts::TAU);
            (t, t + Point::new(a.cos(), a.sin()) * INIT_ERROR_M)
        })
        .collect()
}

fn config() -> AlignConfig {
    let mut c = AlignConfig::default();
    c.paper.frame_width_m = FRAME_M;
    c
}

#[test]
fn a_tiled_region_aligns_exactly_like_the_uncut_field_across_edges_and_corners() {
    let dir = tempfile::tempdir().unwrap();
    let fx = fixture(dir.path(), None);
    let memory = fx.world.rasterize(grid()).unwrap();
    let cfg = config();
    let mut worst_memory_gap = 0.0f64;
    let mut close_to_truth = 0;
    let cases = straddling_cases(&grid());
    for (i, &(truth, prior_at)) in cases.iter().enumerate() {
        let windows = frame(&fx.world, truth, i as u64);
        let prior = Prior {
            position: prior_at,
            emax_m: EMAX_M,
        };
        for method in METHODS {
            let on_single =
                align(&Mea::new(&fx.single, &windows), method, Some(prior), &cfg).unwrap();
            let on_region =
                align(&Mea::new(&fx.region, &windows), method, Some(prior), &cfg).unwrap();
            let on_memory = align(&Mea::new(&memory, &windows), method, Some(prior), &cfg).unwrap();
            let ctx = format!("case {i} ({truth:?}), {}", method.name());
            assert_eq!(on_region.position, on_single.position, "{ctx}");
            assert_eq!(on_region.score, on_single.score, "{ctx}");
            assert_eq!(on_region.evaluations, on_single.evaluations, "{ctx}");
            assert_eq!(
                on_region.confidence.accepted, on_single.confidence.accepted,
                "{ctx}"
            );
            // The in-memory field computes cell norms in another order: equal up to
            // float rounding.
            worst_memory_gap =
                worst_memory_gap.max(on_memory.position.distance(on_region.position));
            close_to_truth += usize::from(on_region.position.distance(truth) < 2.0);
        }
    }
    assert!(
        worst_memory_gap < 1e-3,
        "region and in-memory fixes differ by {worst_memory_gap} m"
    );
    // The cases are real alignments, not degenerate ones.
    assert!(
        close_to_truth * 10 >= cases.len() * METHODS.len() * 9,
        "{close_to_truth} close fixes"
    );
}

#[test]
fn a_frame_over_a_missing_tile_is_not_available_and_one_over_its_edge_matches_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let hole = (1, 1);
    let fx = fixture(dir.path(), Some(hole));
    let g = grid();
    let cfg = config();
    // The hole's centre: the frame and the whole e_max disk around it see no data.
    let centre = g.cell_center(TILE_CELLS + TILE_CELLS / 2, TILE_CELLS + TILE_CELLS / 2);
    let windows = frame(&fx.world, centre, 1);
    let prior = Prior {
        position: centre + Point::new(5.0, -3.0),
        emax_m: EMAX_M,
    };
    assert!(Mea::new(&fx.region, &windows).score(centre).is_none());
    for method in METHODS {
        match align(&Mea::new(&fx.region, &windows), method, Some(prior), &cfg) {
            Err(AlignError::NoCoverage { .. }) => {}
            Ok(fix) => panic!(
                "{}: a fix {:?} over a missing tile",
                method.name(),
                fix.position
            ),
            Err(e) => panic!("{}: unexpected error {e}", method.name()),
        }
    }
    // A frame straddling the hole's west edge: whatever the methods make of the
    // partly covered frame, region and single file (same hole as nodata) agree.
    let edge_x = g.origin_x + (TILE_CELLS as f64 - 0.5) * CELL_M;
    let truth = Point::new(edge_x - 12.0, centre.y + 20.0);
    let windows = frame(&fx.world, truth, 2);
    let prior = Prior {
        position: truth + Point::new(-INIT_ERROR_M, 0.0),
        emax_m: EMAX_M,
    };
    let mut fixes = 0;
    for method in METHODS {
        let a = align(&Mea::new(&fx.single, &windows), method, Some(prior), &cfg);
        let b = align(&Mea::new(&fx.region, &windows), method, Some(prior), &cfg);
        match (a, b) {
            (Ok(a), Ok(b)) => {
                fixes += 1;
                assert_eq!(
                    (a.position, a.score, a.evaluations),
                    (b.position, b.score, b.evaluations)
                );
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!(
                "{}: file {:?} vs region {:?}",
                method.name(),
                a.map(|f| f.position),
                b.map(|f| f.position)
            ),
        }
    }
    assert!(
        fixes > 0,
        "the edge frame should be partly covered, hence alignable"
    );
    // MEA itself is unavailable inside the hole and available beside it.
    let mut v = vec![0.0; D];
    assert!(fx.region.sample(centre, &mut v).is_err());
    assert!(fx.region.sample(g.cell_center(5, 5), &mut v).is_ok());
}

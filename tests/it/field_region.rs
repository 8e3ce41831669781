//! Regions: a field cut into tiles samples exactly like the uncut field, across
//! tile edges and corners; cells of a missing tile are not covered; many threads
//! sampling one region agree with one thread.

use crate::field_common::*;
use embedmatch_core::field::{
    open_field, write_region, EmbeddingField, FieldError, FieldMetadata, Grid, Region,
    StorageDtype, MANIFEST_NAME,
};
use embedmatch_core::geom::Point;
use rand::{Rng, SeedableRng};
use std::path::Path;

const TILE_CELLS: usize = 7;

fn region_meta() -> FieldMetadata {
    meta(grid(30, 25, 12), StorageDtype::F32, 3)
}

fn write_test_region(dir: &Path, meta: &FieldMetadata, hole: Option<(usize, usize)>) -> Region {
    write_region(
        dir,
        meta,
        TILE_CELLS,
        |tr, tc| Some((tr, tc)) != hole,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    Region::open(dir).unwrap()
}

/// Points on and around every tile edge and corner, plus random ones.
fn seam_points(g: &Grid, seed: u64) -> Vec<Point> {
    let mut pts = Vec::new();
    let e = g.extent();
    let s = g.cell_m;
    for k in (TILE_CELLS..g.cols).step_by(TILE_CELLS) {
        for j in (TILE_CELLS..g.rows).step_by(TILE_CELLS) {
            // The boundary between tiles lies between cells k-1 and k.
            let corner = g.cell_center(j, k);
            for (dx, dy) in [
                (-0.5, 0.5),
                (0.0, 0.0),
                (-1.0, 1.0),
                (-0.25, 0.75),
                (0.3, -0.2),
                (-0.999, 0.001),
            ] {
                pts.push(Point::new(corner.x + dx * s, corner.y + dy * s));
            }
        }
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    pts.extend((0..400).map(|_| {
        Point::new(
            rng.random_range(e.min_x..=e.max_x),
            rng.random_range(e.min_y..=e.max_y),
        )
    }));
    pts.retain(|p| e.contains(*p));
    pts
}

fn assert_samples_equal(a: &dyn EmbeddingField, b: &dyn EmbeddingField, pts: &[Point]) {
    let d = a.dims();
    let (mut va, mut xa, mut ya) = (vec![0.0; d], vec![0.0; d], vec![0.0; d]);
    let (mut vb, mut xb, mut yb) = (vec![0.0; d], vec![0.0; d], vec![0.0; d]);
    for &p in pts {
        a.sample_with_gradient(p, &mut va, &mut xa, &mut ya)
            .unwrap();
        b.sample_with_gradient(p, &mut vb, &mut xb, &mut yb)
            .unwrap();
        assert_eq!((&va, &xa, &ya), (&vb, &xb, &yb), "at {p:?}");
    }
}

#[test]
fn tiled_region_samples_bit_identically_to_the_uncut_field() {
    let dir = tempfile::tempdir().unwrap();
    let m = region_meta();
    let region = write_test_region(dir.path(), &m, None);
    assert_eq!(
        region.grid(),
        &m.grid,
        "the region's lattice is the union lattice"
    );
    // 30 rows in tiles of 7: 7+7+7+7+2; 25 cols: 7+7+7+4.
    assert_eq!(region.tiles().count(), 5 * 4);
    let uncut = memory_field(&m.grid);
    let pts = seam_points(&m.grid, 11);
    assert!(pts.len() > 400);
    assert_samples_equal(&uncut, &region, &pts);
    // Every cell of the lattice is found in its tile.
    let mut a = vec![0.0; m.grid.dims];
    let mut b = vec![0.0; m.grid.dims];
    for r in 0..m.grid.rows {
        for c in 0..m.grid.cols {
            a.fill(0.0);
            b.fill(0.0);
            assert!(region.accumulate_cell(r, c, &mut [(1.0, &mut a)]));
            assert!(uncut.accumulate_cell(r, c, &mut [(1.0, &mut b)]));
            assert_eq!(a, b, "cell ({r}, {c})");
        }
    }
    assert!(!region.accumulate_cell(m.grid.rows, 0, &mut [(1.0, &mut a)]));
    region.verify().unwrap();
    // Opened through the generic entry point, it is the same field.
    let generic = open_field(dir.path()).unwrap();
    assert_samples_equal(&uncut, generic.as_ref(), &pts);
}

#[test]
fn a_missing_tile_is_not_covered_and_its_neighbours_still_are() {
    let dir = tempfile::tempdir().unwrap();
    let m = region_meta();
    let hole = (1, 1);
    let region = write_test_region(dir.path(), &m, Some(hole));
    let mut uncut = memory_field(&m.grid);
    let (r0, c0) = (hole.0 * TILE_CELLS, hole.1 * TILE_CELLS);
    for r in r0..r0 + TILE_CELLS {
        for c in c0..c0 + TILE_CELLS {
            uncut.set_missing(r, c).unwrap();
        }
    }
    let g = &m.grid;
    let mut out = vec![0.0; g.dims];
    // Inside the hole, and straddling its edge: no coverage, not a number.
    let inside = g.cell_center(r0 + 3, c0 + 3);
    assert!(region.sample(inside, &mut out).is_err());
    let straddle = Point::new(
        g.cell_center(r0, c0).x - 0.5 * g.cell_m,
        g.cell_center(r0 + 2, c0).y,
    );
    assert!(region.sample(straddle, &mut out).is_err());
    // Everywhere else, the region agrees with the uncut field that has the same hole,
    // including which points are covered.
    for p in seam_points(g, 5) {
        let a = uncut.sample(p, &mut out).map(|_| out.clone());
        let b = region.sample(p, &mut out).map(|_| out.clone());
        assert_eq!(a, b, "at {p:?}");
    }
}

#[test]
fn eight_threads_sampling_one_region_agree_with_one_thread() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(grid(30, 25, 12), StorageDtype::Int8, 3);
    let region = write_test_region(dir.path(), &m, Some((0, 2)));
    let pts = seam_points(&m.grid, 21);
    let single: Vec<Option<Vec<f32>>> = pts
        .iter()
        .map(|&p| {
            let mut v = vec![0.0; m.grid.dims];
            region.sample(p, &mut v).ok().map(|_| v)
        })
        .collect();
    assert!(single.iter().any(|s| s.is_none()) && single.iter().any(|s| s.is_some()));
    std::thread::scope(|s| {
        for t in 0..8usize {
            let (region, pts, single) = (&region, &pts, &single);
            s.spawn(move || {
                // Each thread walks the points in its own order, so tile caches differ.
                for round in 0..3 {
                    for k in 0..pts.len() {
                        let i = (k * (2 * t + 1) + round * 7) % pts.len();
                        let mut v = vec![0.0; m.grid.dims];
                        let got = region.sample(pts[i], &mut v).ok().map(|_| v);
                        assert_eq!(got, single[i], "thread {t}, point {i}");
                    }
                }
            });
        }
    });
}

#[test]
fn broken_regions_are_refused_with_the_reason() {
    let m = region_meta();
    // The manifest itself is wrong: refused at open.
    let err_of = |edit: &dyn Fn(&Path)| -> String {
        let dir = tempfile::tempdir().unwrap();
        write_test_region(dir.path(), &m, None);
        edit(dir.path());
        match Region::open(dir.path()) {
            Ok(_) => panic!("broken region opened"),
            Err(e) => e.to_string(),
        }
    };
    // A tile disagrees with the manifest: opening reads no tile, so this is found
    // when the tile is first read (as damage) and by verify. (Tile (0, 1) is left
    // out, so that moving tile (0, 0) a column east overlaps nothing.)
    let tile_err_of = |edit: &dyn Fn(&Path), cell: (usize, usize)| -> String {
        let dir = tempfile::tempdir().unwrap();
        write_test_region(dir.path(), &m, Some((0, 1)));
        edit(dir.path());
        let region = Region::open(dir.path()).unwrap();
        let mut v = vec![0.0; m.grid.dims];
        assert!(!region.accumulate_cell(cell.0, cell.1, &mut [(1.0, &mut v)]));
        let damage = region.damage().unwrap_err().to_string();
        let verify = region.verify().unwrap_err().to_string();
        assert_eq!(damage, verify);
        verify
    };
    let edit_manifest = |dir: &Path, f: &dyn Fn(&mut serde_json::Value)| {
        let p = dir.join(MANIFEST_NAME);
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    };
    let e = err_of(&|d| std::fs::remove_file(d.join(MANIFEST_NAME)).unwrap());
    assert!(e.contains("no manifest"), "{e}");
    let e = tile_err_of(
        &|d| std::fs::remove_file(d.join("tile_r001_c001.emf")).unwrap(),
        (TILE_CELLS, TILE_CELLS),
    );
    assert!(
        e.contains("tile_r001_c001.emf") && e.contains("cannot open"),
        "{e}"
    );
    let e = tile_err_of(
        &|d| edit_manifest(d, &|v| v["tiles"][0]["col0"] = 1.into()),
        (0, 1),
    );
    assert!(e.contains("is not at cell (0, 1)"), "{e}");
    let e = err_of(&|d| {
        edit_manifest(d, &|v| {
            let dup = v["tiles"][1].clone();
            v["tiles"].as_array_mut().unwrap().push(dup);
        })
    });
    assert!(e.contains("tile tile_r000_c001.emf is listed twice"), "{e}");
    let e = err_of(&|d| {
        edit_manifest(d, &|v| {
            let mut shifted = v["tiles"][1].clone();
            shifted["file"] = "elsewhere.emf".into();
            shifted["row0"] = 3.into();
            v["tiles"].as_array_mut().unwrap().push(shifted);
        })
    });
    assert!(
        e.contains("tiles tile_r000_c001.emf and elsewhere.emf overlap"),
        "{e}"
    );
    let e = err_of(&|d| edit_manifest(d, &|v| v["tiles"][0]["file"] = "../x.emf".into()));
    assert!(e.contains("plain file name"), "{e}");
    let e = err_of(&|d| edit_manifest(d, &|v| v["version"] = 9.into()));
    assert!(e.contains("newer"), "{e}");
    let e = tile_err_of(
        &|d| edit_manifest(d, &|v| v["embedder"]["name"] = "other".into()),
        (0, 0),
    );
    assert!(e.contains("embedder"), "{e}");
    let e = err_of(&|d| std::fs::write(d.join(MANIFEST_NAME), "{not json").unwrap());
    assert!(e.contains("manifest JSON"), "{e}");

    // Rewriting into a finished region is refused rather than mixed.
    let dir = tempfile::tempdir().unwrap();
    write_test_region(dir.path(), &m, None);
    let again = write_region(
        dir.path(),
        &m,
        TILE_CELLS,
        |_, _| true,
        |_, _, _| true,
        &|_| {},
    );
    assert!(matches!(again, Err(FieldError::AlreadyExists { .. })));
}

#[test]
fn an_interrupted_region_write_keeps_finished_tiles_and_refuses_foreign_ones() {
    let dir = tempfile::tempdir().unwrap();
    let m = region_meta();
    let r = write_test_region(dir.path(), &m, None);
    drop(r);
    // As if the write stopped before the manifest: rerunning completes it, keeping tiles.
    std::fs::remove_file(dir.path().join(MANIFEST_NAME)).unwrap();
    let tile = dir.path().join("tile_r000_c000.emf");
    let before = std::fs::metadata(&tile).unwrap().modified().unwrap();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    write_region(
        dir.path(),
        &m,
        TILE_CELLS,
        |_, _| true,
        |r, c, out| {
            calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    assert_eq!(
        calls.into_inner(),
        0,
        "finished tiles must not be recomputed"
    );
    assert_eq!(
        std::fs::metadata(&tile).unwrap().modified().unwrap(),
        before
    );
    let uncut = memory_field(&m.grid);
    assert_samples_equal(
        &uncut,
        &Region::open(dir.path()).unwrap(),
        &seam_points(&m.grid, 1),
    );
    // A rerun with other metadata must not adopt the old tiles.
    std::fs::remove_file(dir.path().join(MANIFEST_NAME)).unwrap();
    let mut other = m.clone();
    other.embedder.preprocessing = "something else".into();
    let err = write_region(
        dir.path(),
        &other,
        TILE_CELLS,
        |_, _| true,
        |_, _, _| true,
        &|_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("embedder.preprocessing"), "{err}");
}

#[test]
fn inspect_describes_a_region_and_verify_names_a_damaged_tile() {
    let dir = tempfile::tempdir().unwrap();
    let m = region_meta();
    write_test_region(dir.path(), &m, Some((4, 3)));
    let run = |args: &[&str]| {
        let out = std::process::Command::new(crate::cli::EMBEDMATCH)
            .arg("inspect")
            .arg(dir.path())
            .args(args)
            .output()
            .unwrap();
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, stdout, _) = run(&["--json", "--verify"]);
    assert!(ok);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["kind"], "region");
    assert_eq!(v["tiles"].as_array().unwrap().len(), 19);
    // Tile (4, 3) is the 2×4 corner: 8 cells missing of 750.
    assert_eq!(v["cells_covered"].as_u64(), Some(750 - 8));
    assert!(v["tiles"]
        .as_array()
        .unwrap()
        .iter()
        .all(|t| t["checksums"] == "ok"));

    let tile = dir.path().join("tile_r002_c001.emf");
    let info = embedmatch_core::field::EmfInfo::read(&tile).unwrap();
    let mut bytes = std::fs::read(&tile).unwrap();
    bytes[info.layout.data_offset as usize + 3 * info.layout.row_bytes as usize] ^= 0x80;
    std::fs::write(&tile, bytes).unwrap();
    let (ok, _, stderr) = run(&["--verify"]);
    assert!(!ok);
    assert!(
        stderr.contains("tile_r002_c001.emf") && stderr.contains("row block 1 (rows 3..6)"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    // Without --verify the damage is not looked for: opening stays cheap.
    assert!(run(&[]).0);
}

/// `synth-field --data-box`: the field only in the tiles meeting the box; the
/// others sparse zero-vector tiles (`--outside zero`) or left out (`absent`).
#[test]
fn synth_field_data_box_fills_only_the_tiles_meeting_the_box() {
    let synth = |out: &Path, outside: &str| {
        let o = std::process::Command::new(crate::cli::EMBEDMATCH)
            .arg("synth-field")
            .arg("--out")
            .arg(out)
            .args(["--size-m", "2000", "2000", "--cell-m", "4", "--dims", "8"])
            .args(["--corr-m", "20", "--seed", "1", "--tile-m", "256"])
            .args(["--data-box", "900", "900", "1100", "1100"])
            .args(["--outside", outside])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        Region::open(out).unwrap()
    };
    let dir = tempfile::tempdir().unwrap();
    let inside = Point::new(1000.0, 1000.0);
    let outside = Point::new(300.0, 1700.0);
    let norm = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
    let mut v = vec![0.0f32; 8];

    let zero = synth(&dir.path().join("zero"), "zero");
    // 501 cells a side in tiles of 64: 8×8 tiles, all listed.
    assert_eq!(zero.manifest().tiles.len(), 64);
    zero.sample(inside, &mut v).unwrap();
    assert!((norm(&v) - 1.0).abs() < 0.05, "a unit vector: {v:?}");
    zero.sample(outside, &mut v).unwrap();
    assert_eq!(norm(&v), 0.0, "a placeholder tile holds zero vectors");
    zero.verify().unwrap();
    // The box meets the tiles on both sides of x = 1024 m and y = 976 m: 2×2 data
    // tiles, the 60 others sparse (a few KB on disk each).
    let mut data_tiles = 0;
    for (entry, tile) in zero.tiles() {
        let tile = tile.unwrap();
        let mut c = vec![0.0f32; 8];
        assert!(tile.accumulate_cell(0, 0, &mut [(1.0, &mut c)]));
        if norm(&c) > 0.0 {
            data_tiles += 1;
        } else {
            #[cfg(unix)]
            {
                use std::os::unix::fs::MetadataExt;
                let m = std::fs::metadata(zero.dir().join(&entry.file)).unwrap();
                assert!(
                    m.blocks() * 512 < m.len() / 4,
                    "{}: {} bytes on disk of {}",
                    entry.file,
                    m.blocks() * 512,
                    m.len()
                );
            }
        }
    }
    assert_eq!(data_tiles, 4);

    let absent = synth(&dir.path().join("absent"), "absent");
    assert_eq!(absent.manifest().tiles.len(), 4);
    absent.sample(inside, &mut v).unwrap();
    assert!(absent.sample(outside, &mut v).is_err(), "no tile there");
}

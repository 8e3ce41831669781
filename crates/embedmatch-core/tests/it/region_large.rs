//! Large regions: opening reads only the manifest, an alignment maps only the
//! tiles near its query (and at most the bound of them), a tile that cannot be
//! opened is reported as damage when read, and hostile manifests (huge tile
//! counts, duplicates, overlaps, blocks outside the lattice) are refused at open
//! with one line. Tiles in any non-overlapping layout read as the uncut field.

use crate::field_common::*;
use embedmatch_core::align::{align, AlignConfig, Method, Prior};
use embedmatch_core::field::{
    fill_field, write_region_with, EmbeddingField, FieldMetadata, FieldWriter, RandomField, Region,
    RegionManifest, StorageDtype, TileKind, MANIFEST_NAME, MAX_REGION_TILES,
};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{Mea, WindowSet};
use std::path::Path;

/// 24×24 tiles of 16 cells (4 m): a 1.5 km square region of 552 listed tiles.
/// (Not more: deleting each tile file of the test's region costs milliseconds on
/// some filesystems, and the point is that tiles away from the query stay
/// closed, which a few hundred show as well as 10⁵; the bench measures 10⁵.)
const TILE_CELLS: usize = 16;
const TILES_PER_SIDE: usize = 24;
const DIMS: usize = 16;
/// Tiles of data: a 5×5 block around the query's tile; every other tile is a
/// zero-vector placeholder, except one column left out.
const QUERY_TILE: (usize, usize) = (14, 9);
const DATA_REACH_TILES: usize = 2;
const ABSENT_COLUMN: usize = 5;
const EMAX_M: f64 = 30.0;
/// Correlation length of the random field: the frame's 48 m span sees several.
const CORR_M: f64 = 12.0;

fn large_meta() -> FieldMetadata {
    let side = TILE_CELLS * TILES_PER_SIDE;
    meta(grid(side, side, DIMS), StorageDtype::F16, 4)
}

fn tile_kind(tr: usize, tc: usize) -> TileKind {
    let near = |a: usize, b: usize| a.abs_diff(b) <= DATA_REACH_TILES;
    if near(tr, QUERY_TILE.0) && near(tc, QUERY_TILE.1) {
        TileKind::Data
    } else if tc == ABSENT_COLUMN {
        TileKind::Absent
    } else {
        TileKind::Zero
    }
}

fn world() -> RandomField {
    RandomField::new(DIMS, CORR_M, 3).unwrap()
}

fn write_large_region(dir: &Path) {
    let (m, world) = (large_meta(), world());
    write_region_with(
        dir,
        &m,
        TILE_CELLS,
        tile_kind,
        |r, c, out| {
            world.eval(m.grid.cell_center(r, c), out);
            true
        },
        &|_| {},
    )
    .unwrap();
}

/// A 7×7 frame of windows 8 m apart, taken from the random field at `truth`
/// (off the lattice: the region holds the field only at cell centres).
fn frame_at(truth: Point) -> WindowSet {
    let world = world();
    let mut set = WindowSet::new(DIMS);
    let mut v = vec![0.0f32; DIMS];
    for i in -3..=3 {
        for j in -3..=3 {
            let o = Point::new(8.0 * f64::from(i), 8.0 * f64::from(j));
            world.eval(truth + o, &mut v);
            set.push(o, &v).unwrap();
        }
    }
    set
}

#[test]
fn a_large_sparse_region_aligns_mapping_only_the_tiles_near_the_query() {
    let dir = tempfile::tempdir().unwrap();
    write_large_region(dir.path());
    let m = large_meta();
    let region = Region::open(dir.path()).unwrap();
    let listed = TILES_PER_SIDE * TILES_PER_SIDE - TILES_PER_SIDE;
    assert_eq!(region.manifest().tiles.len(), listed);
    assert_eq!(region.tile_opens(), 0, "opening maps no tile");

    // The query: inside the query tile, off its centre.
    let g = &m.grid;
    let c = g.cell_center(
        QUERY_TILE.0 * TILE_CELLS + 5,
        QUERY_TILE.1 * TILE_CELLS + 11,
    );
    let truth = Point::new(c.x + 1.3, c.y - 0.7);
    let set = frame_at(truth);
    let prior = Prior {
        position: truth + Point::new(9.0, -7.0),
        emax_m: EMAX_M,
    };
    let fix = align(
        &Mea::new(&region, &set),
        Method::Search,
        Some(prior),
        &AlignConfig::default(),
    )
    .unwrap();
    let err = fix.position.distance(truth);
    assert!(
        err < 1.0,
        "fix {:?} is {err} m from {truth:?}",
        fix.position
    );
    region.damage().unwrap();

    // What the search can read: the prior's disc, plus the frame's ±24 m and the
    // interpolation's one cell. Every mapped tile meets that square.
    let reach = EMAX_M + 24.0 + g.cell_m;
    let mapped = region.mapped_tiles();
    assert!(!mapped.is_empty());
    for &i in &mapped {
        let e = &region.manifest().tiles[i];
        let nw = g.cell_center(e.row0, e.col0);
        let se = g.cell_center(e.row0 + e.rows - 1, e.col0 + e.cols - 1);
        let meets = nw.x - reach <= prior.position.x
            && se.x + reach >= prior.position.x
            && se.y - reach <= prior.position.y
            && nw.y + reach >= prior.position.y;
        assert!(meets, "tile {} is mapped, far from the query", e.file);
    }
    // 64 m tiles and a reach of 58 m: at most a 3×3 block of them.
    assert!(mapped.len() <= 9, "{} tiles mapped", mapped.len());
    assert_eq!(region.tile_opens(), mapped.len(), "no tile opened twice");
}

#[test]
fn the_bound_on_mapped_tiles_holds_and_gives_the_same_fix() {
    let dir = tempfile::tempdir().unwrap();
    write_large_region(dir.path());
    let m = large_meta();
    let c = m.grid.cell_center(
        QUERY_TILE.0 * TILE_CELLS,
        QUERY_TILE.1 * TILE_CELLS + TILE_CELLS - 1,
    );
    // On a tile corner, so that the search reads four tiles.
    let truth = Point::new(c.x + 2.0, c.y + 2.0);
    let set = frame_at(truth);
    let prior = Prior {
        position: truth + Point::new(-6.0, 8.0),
        emax_m: EMAX_M,
    };
    let fix_of = |region: &Region| {
        align(
            &Mea::new(region, &set),
            Method::Search,
            Some(prior),
            &AlignConfig::default(),
        )
        .unwrap()
        .position
    };
    let roomy = Region::open(dir.path()).unwrap();
    let tight = Region::open_with_mapped(dir.path(), 2).unwrap();
    let (a, b) = (fix_of(&roomy), fix_of(&tight));
    assert_eq!(a, b, "unmapping and remapping tiles changes no value read");
    assert!(a.distance(truth) < 1.0, "{a:?} vs {truth:?}");
    assert!(roomy.mapped_tiles().len() >= 4);
    assert!(tight.mapped_tiles().len() <= 2);
    assert!(
        tight.tile_opens() > roomy.tile_opens(),
        "the tight region reopened tiles it had unmapped ({} vs {} opens)",
        tight.tile_opens(),
        roomy.tile_opens()
    );
    tight.damage().unwrap();
}

#[test]
fn a_tile_that_cannot_be_opened_is_damage_when_read_and_fails_verify() {
    let dir = tempfile::tempdir().unwrap();
    let m = meta(grid(12, 10, 8), StorageDtype::F16, 4);
    write_region_with(
        dir.path(),
        &m,
        6,
        |_, _| TileKind::Data,
        |r, c, out| {
            cell_vector(r, c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    let lost = "tile_r001_c000.emf";
    std::fs::remove_file(dir.path().join(lost)).unwrap();
    // Opening reads only the manifest, so the region opens…
    let region = Region::open(dir.path()).unwrap();
    let mut v = vec![0.0f32; 8];
    // …the tiles that are there read as before…
    assert!(region.sample(m.grid.cell_center(2, 2), &mut v).is_ok());
    region.damage().unwrap();
    // …and the lost tile's cells hold no embedding, which damage() names.
    assert!(region.sample(m.grid.cell_center(8, 2), &mut v).is_err());
    let e = region.damage().unwrap_err().to_string();
    assert!(e.contains(lost) && e.contains("cannot open"), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    let e = region.verify().unwrap_err().to_string();
    assert!(e.contains(lost), "{e}");
}

/// Writes a manifest on the small test lattice with the given tile entries.
fn manifest_with(dir: &Path, tiles: &str) {
    let g = grid(12, 10, 8);
    let text = format!(
        r#"{{"format":"emf-region","version":1,"grid":{},"embedder":{{"name":"test-smooth","dims":8,"weights_sha256":"","preprocessing":""}},"tiles":[{tiles}]}}"#,
        serde_json::to_string(&g).unwrap()
    );
    std::fs::write(dir.join(MANIFEST_NAME), text).unwrap();
}

fn open_error(tiles: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    manifest_with(dir.path(), tiles);
    match Region::open(dir.path()) {
        Ok(_) => panic!("a hostile manifest opened: {tiles}"),
        Err(e) => e.to_string(),
    }
}

fn tile(file: &str, row0: usize, col0: usize, rows: usize, cols: usize) -> String {
    format!(r#"{{"file":"{file}","row0":{row0},"col0":{col0},"rows":{rows},"cols":{cols}}}"#)
}

#[test]
fn hostile_manifests_are_refused_at_open_with_one_line() {
    let cases = [
        (
            format!(
                "{},{}",
                tile("a.emf", 0, 0, 6, 5),
                tile("b.emf", 3, 2, 6, 5)
            ),
            "tiles a.emf and b.emf overlap",
        ),
        (
            format!(
                "{},{}",
                tile("a.emf", 0, 0, 6, 5),
                tile("a.emf", 6, 0, 6, 5)
            ),
            "tile a.emf is listed twice",
        ),
        (
            tile("a.emf", usize::MAX, 0, 2, 2),
            "reaches outside the region lattice",
        ),
        (
            tile("a.emf", 0, usize::MAX - 1, 1, 5),
            "reaches outside the region lattice",
        ),
        (tile("a.emf", 0, 0, 0, 5), "has no cells"),
        (tile("../a.emf", 0, 0, 6, 5), "plain file name"),
        (tile("/tmp/a.emf", 0, 0, 6, 5), "plain file name"),
        (String::new(), "lists no tiles"),
    ];
    for (tiles, expected) in cases {
        let e = open_error(&tiles);
        assert!(e.contains(expected), "{tiles}: {e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}

#[test]
fn a_manifest_listing_more_tiles_than_a_region_may_have_is_refused() {
    // One-cell tiles would fit the lattice; the count alone is refused.
    let one = tile("t.emf", 0, 0, 1, 1);
    let mut tiles = String::with_capacity((one.len() + 1) * (MAX_REGION_TILES + 1));
    for k in 0..=MAX_REGION_TILES {
        if k > 0 {
            tiles.push(',');
        }
        tiles.push_str(&one);
    }
    let e = open_error(&tiles);
    assert!(
        e.contains(&format!("lists {} tiles", MAX_REGION_TILES + 1)),
        "{e}"
    );
}

/// Writes the block (row0, col0, rows, cols) of the analytic field on `union` as
/// the tile file `name`.
fn write_tile(dir: &Path, union: &FieldMetadata, name: &str, block: [usize; 4]) -> String {
    let [row0, col0, rows, cols] = block;
    let origin = union.grid.cell_center(row0, col0);
    let mut m = union.clone();
    m.grid.origin_x = origin.x;
    m.grid.origin_y = origin.y;
    (m.grid.rows, m.grid.cols) = (rows, cols);
    let writer = FieldWriter::create(&dir.join(name), m).unwrap();
    fill_field(
        &writer,
        |r, c, out| {
            cell_vector(row0 + r, col0 + c, out);
            true
        },
        &|_| {},
    )
    .unwrap();
    writer.finish().unwrap();
    tile(name, row0, col0, rows, cols)
}

#[test]
fn tiles_not_laid_out_in_bands_read_as_the_uncut_field() {
    // A full-width tile over two that split the lower rows, and a lone corner
    // tile: no band layout, so the region takes its R-tree.
    let dir = tempfile::tempdir().unwrap();
    let m = meta(grid(12, 10, 8), StorageDtype::F32, 4);
    let tiles = [
        write_tile(dir.path(), &m, "top.emf", [0, 0, 5, 10]),
        write_tile(dir.path(), &m, "left.emf", [5, 0, 7, 4]),
        write_tile(dir.path(), &m, "right.emf", [5, 4, 4, 6]),
    ];
    let manifest = RegionManifest::new(m.grid.clone(), m.embedder.clone(), Vec::new());
    let mut v = serde_json::to_value(&manifest).unwrap();
    v["tiles"] = serde_json::from_str(&format!("[{}]", tiles.join(","))).unwrap();
    std::fs::write(dir.path().join(MANIFEST_NAME), v.to_string()).unwrap();
    let region = Region::open(dir.path()).unwrap();
    let uncut = memory_field(&m.grid);
    let (mut a, mut b) = (vec![0.0; 8], vec![0.0; 8]);
    let mut covered = 0;
    for r in 0..12 {
        for c in 0..10 {
            a.fill(0.0);
            b.fill(0.0);
            let got = region.accumulate_cell(r, c, &mut [(1.0, &mut a)]);
            // Rows 9–11 east of column 4 belong to no tile.
            assert_eq!(got, !(r >= 9 && c >= 4), "cell ({r}, {c})");
            if got {
                assert!(uncut.accumulate_cell(r, c, &mut [(1.0, &mut b)]));
                assert_eq!(a, b, "cell ({r}, {c})");
                covered += 1;
            }
        }
    }
    assert_eq!(covered, 50 + 28 + 24);
    // Between the three tiles, bilinear samples read across them.
    let p = m.grid.cell_center(5, 4);
    let q = Point::new(p.x - 1.5, p.y + 2.5);
    region.sample(q, &mut a).unwrap();
    uncut.sample(q, &mut b).unwrap();
    assert_eq!(a, b);
    region.verify().unwrap();
}

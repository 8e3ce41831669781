//! Large regions online: what opening a region of 1, 100 and 10 000 km² costs
//! (time, resident memory) and what an alignment on it costs, against the 1 km²
//! region measured in the same run. Prints a table.
//!
//! Each region is the one `embedmatch synth-field --size-m S S --cell-m 4
//! --window-m 8 --dims 112 --dtype f16 --corr-m 30 --seed 7 --tile-m T --data-box 0
//! 0 1000 1000` writes, made here through the same library call: the 1 km² around
//! the query holds the field (an 8 m effnet-lite0 field's shape), every other tile
//! is a sparse zero-vector tile listed in the manifest. The cells under the query are the same in every
//! region (same lattice points, same random field), so the alignments do the same
//! work and differ only in how the region finds and maps its tiles. Each region is
//! measured in a fresh process, so its resident memory is its own.
//!
//! ```text
//! cargo bench -p embedmatch-core --bench region_scale
//! REGION_BENCH_DIR=DIR cargo bench -p embedmatch-core --bench region_scale   # regions elsewhere
//! ```
//!
//! The regions (about 1.1 GB, mostly the 10⁵ tiles' headers) stay in
//! `target/tmp/region_scale` for the next run; delete it when done:
//!
//! ```text
//! rm -r target/tmp/region_scale
//! ```

use embedmatch_core::align::{align, AlignConfig, Method, Prior};
use embedmatch_core::field::{
    tile_spans, write_region_with, EmbeddingField, FieldMetadata, Grid, RandomField, Region,
    StorageDtype, TileKind,
};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{Mea, WindowSet};
use embedmatch_core::stats::median;
use embedmatch_core::EmbedderIdentity;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

const CELL_M: f64 = 4.0;
const DIMS: usize = 112;
const WINDOW_M: f64 = 8.0;
/// The data box: the 1 km² at the south-west corner, where the query is.
const DATA_SIDE_M: f64 = 1000.0;
const EMAX_M: f64 = 30.0;
const CORR_M: f64 = 30.0;
const SEED: u64 = 7;
/// Opens measured per region (each a fresh open of the manifest).
const OPENS: usize = 7;
/// Times each region is measured, in turn with the others.
const ROUNDS: usize = 3;
/// Alignments measured in steady state.
const STEADY_RUNS: usize = 200;
/// Argument by which the bench runs itself on one region.
const CHILD_FLAG: &str = "--measure-region";

/// (label, side in metres, tile side in metres).
const REGIONS: [(&str, f64, f64); 4] = [
    ("1 km²", 1_000.0, 512.0),
    ("100 km²", 10_000.0, 512.0),
    ("10 000 km²", 100_000.0, 512.0),
    ("10 000 km², 320 m tiles", 100_000.0, 320.0),
];

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == CHILD_FLAG) {
        measure(Path::new(&args[i + 1]));
        return;
    }
    // Kept between runs: writing 10⁵ tiles takes a minute, and deleting them
    // longer on filesystems that discard freed blocks at once.
    let root = std::env::var_os("REGION_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_TARGET_TMPDIR")).join("region_scale"));
    std::fs::create_dir_all(&root).unwrap();
    println!("regions in {}", root.display());
    let dirs: Vec<PathBuf> = REGIONS
        .iter()
        .map(|&(label, side, tile)| {
            let dir = root.join(format!("region_{side}_{tile}"));
            if let Some(s) = make_region(&dir, side, tile) {
                println!("made {label} in {s:.1} s");
            }
            dir
        })
        .collect();
    // Rounds over all regions in turn, so that a change in the machine's other
    // load falls on every region alike; each figure is the median over rounds.
    let mut rows: Vec<Vec<Vec<f64>>> = vec![Vec::new(); REGIONS.len()];
    for _ in 0..ROUNDS {
        for (row, dir) in rows.iter_mut().zip(&dirs) {
            let out = Command::new(std::env::current_exe().unwrap())
                .arg(CHILD_FLAG)
                .arg(dir)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let text = String::from_utf8(out.stdout).unwrap();
            row.push(
                text.split_whitespace()
                    .map(|v| v.parse().unwrap())
                    .collect(),
            );
        }
    }
    println!(
        "4 m cells, {DIMS}-d f16, data in the {DATA_SIDE_M} m square at the query, zero-vector \
         sparse tiles elsewhere; search, e_max {EMAX_M} m, 49 windows; medians of {ROUNDS} rounds"
    );
    println!("| region | tiles | open ms | open CPU ms | RSS after open MB | first alignment ms | alignment ms | alignment CPU ms | peak RSS MB | tiles mapped |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for ((label, _, _), runs) in REGIONS.iter().zip(&rows) {
        let col = |k: usize| median(&runs.iter().map(|r| r[k]).collect::<Vec<_>>());
        println!(
            "| {label} | {:.0} | {:.1} | {:.1} | {:.1} | {:.2} | {:.3} | {:.3} | {:.0} | {:.0} |",
            col(0),
            col(1),
            col(2),
            col(3),
            col(4),
            col(5),
            col(6),
            col(7),
            col(8)
        );
    }
}

/// Writes the region unless a finished one is there; the seconds it took.
fn make_region(dir: &Path, side: f64, tile: f64) -> Option<f64> {
    if dir.join("region.json").exists() {
        return None;
    }
    let t = Instant::now();
    // synth-field's lattice: the north-west cell centre at (0, (cells - 1) × cell).
    let cells = (side / CELL_M).round() as usize + 1;
    let grid = Grid::local(
        Point::new(0.0, (cells - 1) as f64 * CELL_M),
        CELL_M,
        WINDOW_M,
        [cells, cells],
        DIMS,
    );
    let embedder = EmbedderIdentity {
        name: "synthetic".into(),
        dims: DIMS,
        weights_sha256: String::new(),
        preprocessing: format!("synth::RandomField corr_m={CORR_M} seed={SEED}"),
    };
    let meta = FieldMetadata::new(grid.clone(), embedder, Vec::new(), StorageDtype::F16);
    let world = RandomField::new(DIMS, CORR_M, SEED).unwrap();
    let tile_cells = (tile / CELL_M).round() as usize;
    let spans = tile_spans(cells, tile_cells);
    // The tiles meeting the data box, as `--data-box` chooses them.
    let kind = |tr: usize, tc: usize| {
        let ((r0, rows), (c0, cols)) = (spans[tr], spans[tc]);
        let (nw, se) = (
            grid.cell_center(r0, c0),
            grid.cell_center(r0 + rows - 1, c0 + cols - 1),
        );
        let h = 0.5 * CELL_M;
        let meets = nw.x - h <= DATA_SIDE_M && se.y - h <= DATA_SIDE_M;
        if meets {
            TileKind::Data
        } else {
            TileKind::Zero
        }
    };
    write_region_with(
        dir,
        &meta,
        tile_cells,
        kind,
        |r, c, out| {
            world.eval(grid.cell_center(r, c), out);
            true
        },
        &|_| {},
    )
    .unwrap();
    Some(t.elapsed().as_secs_f64())
}

/// `VmRSS` and `VmHWM` of this process, MB.
fn rss_mb() -> (f64, f64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    (kb("VmRSS:") / 1e3, kb("VmHWM:") / 1e3)
}

/// A 7×7 frame of windows 8 m apart, sampled from the field at `truth`.
fn frame(field: &dyn EmbeddingField, truth: Point) -> WindowSet {
    let mut set = WindowSet::new(DIMS);
    let mut v = vec![0.0f32; DIMS];
    for i in -3..=3 {
        for j in -3..=3 {
            let o = Point::new(8.0 * f64::from(i), 8.0 * f64::from(j));
            field.sample(truth + o, &mut v).unwrap();
            set.push(o, &v).unwrap();
        }
    }
    set
}

fn align_ms(region: &Region, set: &WindowSet, prior: Prior, truth: Point) -> f64 {
    let t = Instant::now();
    let fix = align(
        &Mea::new(region, set),
        Method::Search,
        Some(prior),
        &AlignConfig::default(),
    )
    .unwrap();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let err = fix.position.distance(truth);
    assert!(err < 2.0, "fix {err} m from the truth");
    ms
}

/// CPU time of the calling thread and of the process, ms.
fn cpu_ms() -> (f64, f64) {
    let read = |clock| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes only the timespec it is given.
        unsafe { libc::clock_gettime(clock, &mut ts) };
        ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
    };
    (
        read(libc::CLOCK_THREAD_CPUTIME_ID),
        read(libc::CLOCK_PROCESS_CPUTIME_ID),
    )
}

/// The child: one region; prints its figures, space-separated.
fn measure(dir: &Path) {
    let mut opens = Vec::new();
    let mut open_cpu = Vec::new();
    let mut rss_open = 0.0;
    for k in 0..OPENS {
        let (c, _) = cpu_ms();
        let t = Instant::now();
        let region = Region::open(dir).unwrap();
        opens.push(t.elapsed().as_secs_f64() * 1e3);
        open_cpu.push(cpu_ms().0 - c);
        if k == 0 {
            rss_open = rss_mb().0;
        }
        drop(region);
    }
    let truth = Point::new(500.0, 500.0);
    let prior = Prior {
        position: truth + Point::new(9.0, -7.0),
        emax_m: EMAX_M,
    };
    let set = frame(&Region::open(dir).unwrap(), truth);
    // The frame's sampling mapped the tiles under it; a fresh region measures the
    // first alignment from nothing mapped.
    let region = Region::open(dir).unwrap();
    let first = align_ms(&region, &set, prior, truth);
    let mut steady = Vec::new();
    let mut steady_cpu = Vec::new();
    for _ in 0..STEADY_RUNS {
        let (_, c) = cpu_ms();
        steady.push(align_ms(&region, &set, prior, truth));
        steady_cpu.push(cpu_ms().1 - c);
    }
    region.damage().unwrap();
    let (_, peak) = rss_mb();
    println!(
        "{} {} {} {} {} {} {} {} {}",
        region.manifest().tiles.len(),
        median(&opens),
        median(&open_cpu),
        rss_open,
        first,
        median(&steady),
        median(&steady_cpu),
        peak,
        region.mapped_tiles().len()
    );
}

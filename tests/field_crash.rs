//! Crash safety, for real: the writer runs in a child process (this test binary
//! re-executed), is killed with SIGKILL after a random number of rows, and the
//! partial file is resumed — sometimes after a second kill — to a file whose data
//! section is byte-identical to one written without interruption.

mod field_common;

use embedmatch::field::{
    fill_field, partial_path, EmfInfo, FieldError, FieldMetadata, FieldWriter, MmapField,
    StorageDtype,
};
use field_common::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

/// Environment variables that turn the child test into the writer process.
const CHILD_PATH_ENV: &str = "EMF_CRASH_CHILD_PATH";
const CHILD_SEED_ENV: &str = "EMF_CRASH_CHILD_SEED";
const ROWS: usize = 48;
const BLOCK_ROWS: u32 = 4;
const PRODUCERS: usize = 4;
/// Per-row pause in the child, so that the kill lands while rows are in flight.
const ROW_DELAY: Duration = Duration::from_millis(3);
const TRIALS: u64 = 5;
/// Rows are shuffled within windows of this many rows.
const SHUFFLE_WINDOW: usize = 8;

fn crash_meta() -> FieldMetadata {
    meta(grid(ROWS, 24, 12), StorageDtype::F16, BLOCK_ROWS)
}

/// Writes the field's missing rows from several threads in a shuffled order,
/// printing `row N` after each row is written.
fn produce(path: &Path, seed: u64, delay: Duration, announce: bool) -> Result<PathBuf, FieldError> {
    let writer = FieldWriter::create(path, crash_meta())?;
    let g = writer.metadata().grid.clone();
    // Rows in a locally shuffled order (the threads add their own disorder), so
    // that blocks complete while others are still open, as in a real prep.
    let mut rows = writer.missing_rows();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    rows.chunks_mut(SHUFFLE_WINDOW)
        .for_each(|w| w.shuffle(&mut rng));
    rows.reverse();
    let queue = Mutex::new(rows);
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..PRODUCERS)
            .map(|_| {
                s.spawn(|| -> Result<(), FieldError> {
                    loop {
                        let Some(r) = queue.lock().unwrap_or_else(|p| p.into_inner()).pop() else {
                            return Ok(());
                        };
                        let mut v = vec![0.0; g.cols * g.dims];
                        for (c, cell) in v.chunks_exact_mut(g.dims).enumerate() {
                            cell_vector(r, c, cell);
                        }
                        std::thread::sleep(delay);
                        writer.write_row(r, &v)?;
                        if announce {
                            println!("row {r}");
                        }
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .try_for_each(|w| w.join().unwrap_or(Ok(())))
    })?;
    writer.finish()
}

/// The writer process. Ignored in normal runs; the parent runs it with
/// `--ignored` and the path to write in the environment.
#[test]
#[ignore = "child process of crash_mid_write_then_resume_gives_identical_data"]
fn crash_child_writer() {
    let path = std::env::var(CHILD_PATH_ENV).expect("run only as the crash test's child process");
    let seed: u64 = std::env::var(CHILD_SEED_ENV)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    produce(Path::new(&path), seed, ROW_DELAY, true).expect("child writer failed");
}

/// Runs the child writer and SIGKILLs it once it has reported `kill_after` rows.
/// Returns how many rows it reported.
fn run_child_and_kill(path: &Path, seed: u64, kill_after: usize) -> usize {
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args([
            "--exact",
            "crash_child_writer",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_PATH_ENV, path)
        .env(CHILD_SEED_ENV, seed.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut reported = 0;
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        if line.starts_with("row ") {
            reported += 1;
            if reported == kill_after {
                break;
            }
        }
    }
    // Child::kill sends SIGKILL on Unix: no destructor, no flush, no finish().
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "the child must have been killed, not finished"
    );
    reported
}

#[test]
fn crash_mid_write_then_resume_gives_identical_data() {
    let dir = tempfile::tempdir().unwrap();
    let reference = produce(&dir.path().join("reference.emf"), 99, Duration::ZERO, false).unwrap();
    let ref_data = data_section(&reference);
    let ref_crc = EmfInfo::read(&reference).unwrap().block_crc;
    let mut rng = rand::rngs::StdRng::seed_from_u64(2024);
    let mut resumed_blocks_seen = 0;
    for trial in 0..TRIALS {
        let path = dir.path().join(format!("trial{trial}.emf"));
        let kills = 1 + (trial % 2) as usize;
        for k in 0..kills {
            let kill_after = rng.random_range(1..ROWS / 2);
            let reported = run_child_and_kill(&path, trial * 10 + k as u64, kill_after);
            assert_eq!(reported, kill_after, "trial {trial}: child stopped early");
            assert!(
                !path.exists(),
                "trial {trial}: a killed writer must not leave a complete-looking file"
            );
            let partial = partial_path(&path);
            assert!(matches!(
                MmapField::open(&partial),
                Err(FieldError::Incomplete { .. })
            ));
            let info = EmfInfo::read(&partial).unwrap();
            assert!(!info.complete);
        }
        let writer = FieldWriter::create(&path, crash_meta()).unwrap();
        resumed_blocks_seen += writer.resumed_blocks();
        fill_field(
            &writer,
            |r, c, out| {
                cell_vector(r, c, out);
                true
            },
            &|_| {},
        )
        .unwrap();
        let done = writer.finish().unwrap();
        let field = MmapField::open(&done).unwrap();
        field.verify().unwrap();
        assert_eq!(
            EmfInfo::read(&done).unwrap().block_crc,
            ref_crc,
            "trial {trial}"
        );
        assert!(
            data_section(&done) == ref_data,
            "trial {trial}: data section differs from the uninterrupted write"
        );
    }
    // The resumes must have kept work, or this test would not exercise resuming.
    assert!(
        resumed_blocks_seen > 0,
        "no trial resumed any finished block"
    );
}

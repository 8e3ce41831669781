//! Crash safety, for real: the writer runs in a child process (this test binary
//! re-executed), is killed with SIGKILL after a random number of rows, and the
//! partial file is resumed — sometimes after a second kill — to a file whose data
//! section is byte-identical to one written without interruption.

use crate::field_common::*;
use embedmatch_core::field::{
    partial_path, scratch_path, EmfInfo, FieldError, FieldMetadata, FieldWriter, MmapField,
    StorageDtype,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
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
/// Children killed the moment their file appears.
const KILL_AT_CREATION_TRIALS: u64 = 20;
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

/// Starts the child writer on `path`.
fn spawn_child(path: &Path, seed: u64, stdout: Stdio) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "field_crash::crash_child_writer",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_PATH_ENV, path)
        .env(CHILD_SEED_ENV, seed.to_string())
        .stdout(stdout)
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Runs the child writer and SIGKILLs it once it has reported `kill_after` rows.
/// Returns how many rows it reported.
fn run_child_and_kill(path: &Path, seed: u64, kill_after: usize) -> usize {
    let mut child = spawn_child(path, seed, Stdio::piped());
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
        let done = fill_and_finish(writer);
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

#[test]
fn a_kill_while_the_file_is_being_created_leaves_a_state_that_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let reference = produce(&dir.path().join("reference.emf"), 99, Duration::ZERO, false).unwrap();
    let ref_data = data_section(&reference);

    // Killed before the header was written: only the scratch name exists, sized
    // but blank, or cut short.
    for (name, leftover) in [("blank", vec![0u8; 4096]), ("empty", vec![])] {
        let path = dir.path().join(format!("{name}.emf"));
        let scratch = scratch_path(&partial_path(&path));
        std::fs::write(&scratch, &leftover).unwrap();
        let writer = FieldWriter::create(&path, crash_meta()).unwrap();
        assert_eq!(writer.resumed_blocks(), 0, "{name}");
        assert!(!scratch.exists(), "{name}: the scratch name was kept");
        let done = fill_and_finish(writer);
        assert!(data_section(&done) == ref_data, "{name}: data differs");
    }

    // Killed after the link, before the scratch name was removed: both names
    // are the one partial file, which resumes.
    let path = dir.path().join("linked.emf");
    let killed_after = run_child_and_kill(&path, 5, 8);
    assert_eq!(killed_after, 8);
    let partial = partial_path(&path);
    let scratch = scratch_path(&partial);
    std::fs::hard_link(&partial, &scratch).unwrap();
    let writer = FieldWriter::create(&path, crash_meta()).unwrap();
    assert!(!scratch.exists(), "the scratch link was kept");
    let done = fill_and_finish(writer);
    assert!(data_section(&done) == ref_data, "linked: data differs");
}

#[test]
fn a_partial_file_without_a_header_is_refused_with_what_to_do() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.emf");
    let partial = partial_path(&path);
    std::fs::write(&partial, vec![0u8; 8192]).unwrap();
    let err = FieldWriter::create(&path, crash_meta()).err().unwrap();
    assert!(matches!(err, FieldError::UnusablePartial { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("t.emf.partial"), "{msg}");
    assert!(msg.contains("delete it to start over"), "{msg}");
    assert!(!msg.contains('\n'), "{msg}");
}

#[test]
fn killed_as_soon_as_its_file_appears_a_writer_always_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let reference = produce(&dir.path().join("reference.emf"), 99, Duration::ZERO, false).unwrap();
    let ref_data = data_section(&reference);
    for trial in 0..KILL_AT_CREATION_TRIALS {
        let path = dir.path().join(format!("t{trial}.emf"));
        let partial = partial_path(&path);
        let scratch = scratch_path(&partial);
        let mut child = spawn_child(&path, trial, Stdio::null());
        // Busy-wait: the window between creating the file and writing its
        // header is microseconds long.
        while !partial.exists() && !scratch.exists() {
            if child.try_wait().unwrap().is_some() {
                break;
            }
        }
        child.kill().unwrap();
        child.wait().unwrap();
        let writer = FieldWriter::create(&path, crash_meta())
            .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        let done = fill_and_finish(writer);
        assert!(
            data_section(&done) == ref_data,
            "trial {trial}: data differs"
        );
    }
}

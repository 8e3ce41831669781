//! `embedmatch-prep --shard K/N`, `--finish` and `--plan-only` end to end:
//! shards killed, resumed and finished in any order give the bytes of one
//! process; finishing early names the missing shards (exit 75) and writes
//! nothing; the plan's estimate matches the run; and a Slurm job array of shards
//! with a finish job after it makes the same region.

use crate::prep::{blocks_done, kill_when, prep, raster, stderr};
use crate::prep_common::*;
use embedmatch_core::field::{partial_path, MANIFEST_NAME};
use std::path::Path;
use std::process::Output;

fn finish(dir: &Path) -> Output {
    crate::cli::output(
        crate::cli::PREP,
        &[std::ffi::OsStr::new("--finish"), dir.as_os_str()],
    )
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stderr(o)))
}

#[test]
fn shards_killed_resumed_and_finished_in_any_order_give_the_region_of_one_process() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let reference = dir.path().join("reference");
    let whole = prep(&input, &reference, &[]);
    assert!(whole.status.success(), "{}", stderr(&whole));
    let out = dir.path().join("sharded");
    // Shard 2 of 4 is killed inside its tile, with one row block written.
    kill_when(&input, &out, &["--shard", "2/4"], || {
        std::fs::read_dir(&out).is_ok_and(|entries| {
            entries.filter_map(Result::ok).any(|e| {
                let p = e.path();
                p.to_string_lossy().ends_with(".emf.partial") && blocks_done(&p) >= 1
            })
        })
    });
    for k in ["3/4", "0/4"] {
        let o = prep(&input, &out, &["--shard", k]);
        assert!(o.status.success(), "shard {k}: {}", stderr(&o));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("--finish"),
            "shard {k} does not say what comes next"
        );
    }
    let early = finish(&out);
    assert_eq!(early.status.code(), Some(75), "{}", stderr(&early));
    assert!(
        stderr(&early).contains("2 of 4 shards not finished (1, 2)"),
        "{}",
        stderr(&early)
    );
    assert!(!out.join(MANIFEST_NAME).exists());
    let refused = prep(&input, &out, &["--shard", "2/4"]);
    assert!(!refused.status.success());
    assert!(
        stderr(&refused).contains("--resume"),
        "{}",
        stderr(&refused)
    );
    let resumed = prep(&input, &out, &["--shard", "2/4", "--resume", "--json"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert_eq!(json(&resumed)["outcome"]["mode"], "resumed");
    let last = prep(&input, &out, &["--shard", "1/4"]);
    assert!(last.status.success(), "{}", stderr(&last));
    let done = finish(&out);
    assert!(done.status.success(), "{}", stderr(&done));
    assert!(String::from_utf8_lossy(&done.stdout).contains("finished"));
    assert_same_region(&reference, &out);
    assert!(tile_files(&out).iter().all(|t| !partial_path(t).exists()));
}

#[test]
fn a_shard_of_another_count_or_other_inputs_is_refused_naming_the_difference() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let out = dir.path().join("region");
    let first = prep(&input, &out, &["--shard", "0/2"]);
    assert!(first.status.success(), "{}", stderr(&first));
    // Other imagery at the same place.
    let elsewhere = dir.path().join("other");
    std::fs::create_dir(&elsewhere).unwrap();
    let other = png_raster(
        &elsewhere,
        "map",
        (ORIGIN_X, ORIGIN_Y),
        (512, 384),
        0.25,
        |x, y| texture(y, x),
    );
    for (raster, shard, named) in [
        (&input, "1/3", "the shard count"),
        (&other, "1/2", "the input rasters"),
    ] {
        let extra = ["--shard", shard];
        let o = prep(raster, &out, &extra);
        assert_eq!(o.status.code(), Some(1), "{extra:?}");
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{e}");
        assert!(e.contains(named), "{extra:?}: {e}");
    }
    let bad = prep(&input, &out, &["--shard", "2/2"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("0 to 1"), "{}", stderr(&bad));
}

#[test]
fn the_plan_writes_nothing_and_its_estimate_matches_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let input = raster(dir.path());
    let out = dir.path().join("region");
    let plan = prep(&input, &out, &["--plan-only", "--shard", "0/3", "--json"]);
    assert!(plan.status.success(), "{}", stderr(&plan));
    assert!(!out.exists(), "--plan-only wrote {}", out.display());
    let p = json(&plan);
    let run = prep(&input, &out, &["--json"]);
    assert!(run.status.success(), "{}", stderr(&run));
    let r = json(&run);
    assert_eq!(p["tiles"], r["outcome"]["tiles"]);
    let present = r["outcome"]["coverage"]["present"].as_f64().unwrap();
    let imaged = p["imaged_cells"].as_f64().unwrap();
    assert!(
        (imaged - present).abs() <= 0.02 * present,
        "estimated {imaged} imaged cells, the run embedded {present}"
    );
    // The size of this run's dtype (f16, listed first) against the files written.
    assert_eq!(p["field_bytes"][0]["dtype"], "f16");
    let estimated = p["field_bytes"][0]["bytes"].as_f64().unwrap();
    let written: u64 = tile_files(&out)
        .iter()
        .map(|t| std::fs::metadata(t).unwrap().len())
        .sum();
    assert!(
        (estimated - written as f64).abs() <= 0.01 * written as f64,
        "estimated {estimated} bytes, wrote {written}"
    );
    let f32_bytes = p["field_bytes"][1]["bytes"].as_f64().unwrap();
    assert!(
        f32_bytes > 1.8 * estimated,
        "f32 {f32_bytes} vs f16 {estimated}"
    );
    let m = &p["measured"];
    assert!(m["windows"].as_u64().unwrap() > 0);
    assert!(m["windows_per_second"].as_f64().unwrap() > 0.0);
    assert!(p["machine_hours"].as_f64().unwrap() > 0.0);
    assert_eq!(p["shards"]["count"], 3);
    assert!(p["shard_hours"].as_f64().unwrap() < p["machine_hours"].as_f64().unwrap());
}

/// A single-node Slurm (munged, slurmctld, slurmd) brought up for the test in a
/// temporary directory and stopped when dropped.
#[cfg(has_slurm)]
struct LocalCluster {
    dir: tempfile::TempDir,
    conf: std::path::PathBuf,
}

#[cfg(has_slurm)]
impl LocalCluster {
    fn start() -> LocalCluster {
        let dir = tempfile::tempdir().unwrap();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/slurm/local-cluster.sh");
        // Two free ports in a row for the controller and the node daemon.
        let port = (20000..40000)
            .step_by(2)
            .find(|&p| {
                std::net::TcpListener::bind(("0.0.0.0", p)).is_ok()
                    && std::net::TcpListener::bind(("0.0.0.0", p + 1)).is_ok()
            })
            .expect("no free port pair");
        let o = std::process::Command::new(&script)
            .arg("start")
            .arg(dir.path())
            .env("SLURM_LOCAL_PORT", port.to_string())
            .output()
            .unwrap();
        let cluster = LocalCluster {
            conf: dir.path().join("slurm.conf"),
            dir,
        };
        assert!(
            o.status.success(),
            "the local Slurm cluster did not start: {}{}",
            stderr(&o),
            cluster.logs()
        );
        cluster
    }

    fn logs(&self) -> String {
        ["slurmctld.log", "slurmd.log"]
            .iter()
            .map(|f| {
                let text = std::fs::read_to_string(self.dir.path().join(f)).unwrap_or_default();
                let tail: Vec<&str> = text.lines().rev().take(15).collect();
                format!(
                    "\n--- {f}\n{}",
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                )
            })
            .collect()
    }

    fn command(&self, program: &str) -> std::process::Command {
        let mut c = std::process::Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }
}

#[cfg(has_slurm)]
impl Drop for LocalCluster {
    fn drop(&mut self) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/slurm/local-cluster.sh");
        let _ = std::process::Command::new(script)
            .arg("stop")
            .arg(self.dir.path())
            .output();
    }
}

#[test]
#[cfg_attr(
    not(has_slurm),
    ignore = "needs Slurm and munge (tools/setup-slurm.sh) and root to bring up a local cluster"
)]
fn a_slurm_array_of_shards_and_a_finish_job_make_the_region_of_one_process() {
    #[cfg(has_slurm)]
    {
        use std::time::{Duration, Instant};
        let dir = tempfile::tempdir().unwrap();
        let input = raster(dir.path());
        let reference = dir.path().join("reference");
        let whole = prep(&input, &reference, &[]);
        assert!(whole.status.success(), "{}", stderr(&whole));
        let cluster = LocalCluster::start();
        let out = dir.path().join("sharded");
        let submit = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/slurm/submit.sh");
        let o = cluster
            .command(submit.to_str().unwrap())
            .arg("4")
            .arg(&out)
            .arg(&input)
            .args(crate::prep::PREP_ARGS)
            .env("EMBEDMATCH_PREP", crate::cli::PREP)
            .output()
            .unwrap();
        assert!(o.status.success(), "submit: {}", stderr(&o));
        let ids = String::from_utf8_lossy(&o.stdout).trim().to_string();
        let finish_id = ids
            .split_whitespace()
            .nth(1)
            .expect("two job ids")
            .to_string();
        // Wait for the finish job to leave the queue.
        let start = Instant::now();
        loop {
            let q = cluster
                .command("squeue")
                .args(["-h", "-j", &finish_id, "-o", "%T"])
                .output()
                .unwrap();
            let state = String::from_utf8_lossy(&q.stdout).trim().to_string();
            if state.is_empty() {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(300),
                "finish job {finish_id} still {state} after 5 minutes{}",
                cluster.logs()
            );
            std::thread::sleep(Duration::from_millis(500));
        }
        let logs = dir.path().join("sharded.slurm-logs");
        let shown: String = std::fs::read_dir(&logs)
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .map(|e| {
                        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                        format!("\n--- {}\n{text}", e.file_name().to_string_lossy())
                    })
                    .collect()
            })
            .unwrap_or_default();
        assert!(out.join(MANIFEST_NAME).exists(), "no region.json{shown}");
        for k in 0..4 {
            assert!(
                out.join(format!("shards/shard-{k}-of-4.json")).exists(),
                "shard {k} did not record itself{shown}"
            );
        }
        assert_same_region(&reference, &out);
    }
}

//! `embedmatch align --stream --mavlink` against pymavlink as the vehicle, on the
//! loopback (tools/mavlink_vehicle.py): the GPS_INPUT the vehicle decodes is the
//! fix the stream printed, with the σ and the frame's time; the pose came from
//! the vehicle's ATTITUDE and GLOBAL_POSITION_INT; heartbeats arrive; a refused
//! fix sends nothing; garbage on the socket does not stop the link. And the bad
//! endpoints: one line, non-zero exit, before anything is loaded.

use crate::cli::{command, embedmatch, EMBEDMATCH};
use crate::online_common::{SceneFixture, FRAME_HFOV_DEG, WINDOW_M};
use embedmatch_core::camera::Pose;
use embedmatch_core::geo::Crs;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

/// Longest wait for any one line from either end.
const LINE_WAIT: Duration = Duration::from_secs(60);
/// After the vehicle starts streaming, time for its messages to reach our end.
const SETTLE: Duration = Duration::from_millis(400);
/// A little over one heartbeat period.
const HEARTBEAT_WAIT: Duration = Duration::from_millis(1200);
/// 2026-06-01T12:00:00.250Z, the frame's time in the requests.
const FRAME_TIME_USEC: u64 = 1_780_315_200_250_000;
const YAW_DEG: f64 = 30.0;
const PITCH_DEG: f64 = 4.0;
/// The vehicle's roll: right wing down tilts a body-fixed camera's view left.
const VEHICLE_ROLL_DEG: f64 = 3.0;
const RELATIVE_ALT_M: f64 = 100.0;
const ALT_MSL_M: f64 = 312.5;

/// Lines of a child's stdout, read on a thread so that waits are bounded.
fn lines_of(out: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn next_json(rx: &Receiver<String>, what: &str) -> Value {
    let line = rx
        .recv_timeout(LINE_WAIT)
        .unwrap_or_else(|_| panic!("{what}: no line within {LINE_WAIT:?}"));
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("{what}: {e}: {line}"))
}

/// Reads the vehicle's lines until `event`, keeping the messages on the way.
fn wait_for_event(v: &mut Vehicle, event: &str) {
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < LINE_WAIT, "vehicle never said {event}");
        let e = next_json(&v.lines, "vehicle");
        if e["event"] == event {
            return;
        }
        v.keep(e);
    }
}

struct Vehicle {
    child: Child,
    lines: Receiver<String>,
    port: u16,
    /// Messages decoded so far.
    messages: Vec<Value>,
}

impl Vehicle {
    fn keep(&mut self, e: Value) {
        match e["event"].as_str() {
            Some("message") => self.messages.push(e),
            Some("bad_data") => panic!("pymavlink could not decode what we sent: {e}"),
            _ => {}
        }
    }
}

fn start_vehicle(lat: f64, lon: f64, garbage: bool) -> Vehicle {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/mavlink_vehicle.py");
    let mut cmd = Command::new(embedmatch_cli::commands::eval::baselines_python());
    cmd.arg(script).args([
        "--listen",
        "127.0.0.1:0",
        "--lat",
        &lat.to_string(),
        "--lon",
        &lon.to_string(),
        "--yaw-deg",
        &YAW_DEG.to_string(),
        "--pitch-deg",
        &PITCH_DEG.to_string(),
        "--roll-deg",
        &VEHICLE_ROLL_DEG.to_string(),
        "--relative-alt-m",
        &RELATIVE_ALT_M.to_string(),
        "--alt-msl-m",
        &ALT_MSL_M.to_string(),
        "--timeout-s",
        "120",
    ]);
    if garbage {
        cmd.arg("--garbage");
    }
    let mut child = cmd
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the vehicle script starts");
    let lines = lines_of(child.stdout.take().unwrap());
    let port = next_json(&lines, "vehicle")["port"].as_u64().unwrap() as u16;
    Vehicle {
        child,
        lines,
        port,
        messages: Vec::new(),
    }
}

/// Closes the vehicle's stdin and returns every message it decoded.
fn finish_vehicle(mut v: Vehicle) -> (Vec<Value>, Value) {
    drop(v.child.stdin.take());
    loop {
        let e = next_json(&v.lines, "vehicle");
        if e["event"] == "done" {
            assert!(v.child.wait().unwrap().success());
            return (v.messages, e["counts"].clone());
        }
        v.keep(e);
    }
}

struct Ours {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

/// Our end, sending the local-frame message `local` (`--mavlink-vision` or
/// `--mavlink-odometry`) beside GPS_INPUT.
fn start_ours(region: &Path, port: u16, rule: &Path, local: &str) -> Ours {
    let mut child = command(EMBEDMATCH)
        .args([
            "align",
            "--field",
            region.to_str().unwrap(),
            "--stream",
            "--hfov",
            &FRAME_HFOV_DEG.to_string(),
            "--accept-rule",
            rule.to_str().unwrap(),
            "--mavlink",
            &format!("udpout:127.0.0.1:{port}"),
            local,
            "--fix-sigma-m",
            "1.5",
            "--alt-sigma-m",
            "8",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("embedmatch starts");
    let stdin = child.stdin.take().unwrap();
    let lines = lines_of(child.stdout.take().unwrap());
    Ours {
        child,
        stdin,
        lines,
    }
}

fn ask(ours: &mut Ours, request: Value) -> Value {
    writeln!(ours.stdin, "{request}").unwrap();
    ours.stdin.flush().unwrap();
    next_json(&ours.lines, "embedmatch")
}

/// Closes our stdin; our stderr's last line (the summary).
fn finish_ours(ours: Ours) -> String {
    drop(ours.stdin);
    let out = ours.child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stderr}");
    stderr.lines().last().unwrap_or_default().to_string()
}

fn rule_file(dir: &Path, name: &str, align: Value) -> PathBuf {
    let p = dir.join(name);
    let doc = json!({
        "format": "embedmatch-accept-rule",
        "version": 1,
        "embedder": "effnet-lite0",
        "window_m": WINDOW_M,
        "align": align,
    });
    std::fs::write(&p, doc.to_string()).unwrap();
    p
}

/// The camera's pose over scene point (east, south) of `fx`: the vehicle's yaw
/// and pitch, minus its roll.
fn camera_pose(fx: &SceneFixture, east: f64, south: f64) -> Pose {
    Pose {
        position: fx.at(east, south),
        altitude_m: RELATIVE_ALT_M,
        heading_deg: YAW_DEG,
        pitch_deg: PITCH_DEG,
        roll_deg: -VEHICLE_ROLL_DEG,
    }
}

/// Scene 42 with its summer frames, and its summer field prepared in a
/// temporary directory (kept as long as the returned handle).
fn summer_region() -> (SceneFixture, tempfile::TempDir, PathBuf) {
    let effnet = crate::online_common::load_effnet();
    let fx = SceneFixture::new(42).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let region = fx.prep_summer_region(&effnet, &dir.path().join("r"), |_, _| true);
    (fx, dir, region)
}

/// A rule file that accepts every fix.
fn accept_all(dir: &Path) -> PathBuf {
    rule_file(
        dir,
        "all.json",
        json!({"min_margin": -2.0, "min_z": 0.0, "min_votes": 0.0, "min_peak": -1.0}),
    )
}

/// A vehicle whose position estimate is 9 m off `truth` (6 m east, 6.7 m
/// south: the prior), and our stream linked to it with `output` and `rule`,
/// both running and past the first heartbeat.
fn link(region: &Path, truth: &Pose, rule: &Path, garbage: bool, output: &str) -> (Vehicle, Ours) {
    let crs = Crs::parse("EPSG:32634").unwrap();
    let prior = crs
        .xy_to_wgs84(truth.position.x + 6.0, truth.position.y - 6.7)
        .unwrap();
    let mut vehicle = start_vehicle(prior.lat, prior.lon, garbage);
    let ours = start_ours(region, vehicle.port, rule, output);
    wait_for_event(&mut vehicle, "streaming");
    std::thread::sleep(SETTLE);
    (vehicle, ours)
}

fn gps_week_ms(unix_usec: u64) -> (u64, u64) {
    let gps_ms = unix_usec / 1000 - 315_964_800_000 + 18_000;
    (gps_ms / 604_800_000, gps_ms % 604_800_000)
}

#[test]
// One attribute for both needs: two `ignore`s on one test are refused where
// neither is met.
#[cfg_attr(
    not(all(has_effnet_weights, has_pymavlink)),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh) and pymavlink in cache/venv (tools/setup-mavlink.sh)"
)]
fn fixes_reach_pymavlink_as_gps_input_with_the_vehicles_pose() {
    let (fx, dir, region) = summer_region();
    let truth = camera_pose(&fx, 160.0, 150.0);
    let frame = dir.path().join("frame.png");
    fx.frame(truth).rgb.save(&frame).unwrap();
    let crs = Crs::parse("EPSG:32634").unwrap();
    let truth_ll = crs.xy_to_wgs84(truth.position.x, truth.position.y).unwrap();

    // Run 1: garbage first, then an accepted fix and an error line.
    let all = accept_all(dir.path());
    let (vehicle, mut ours) = link(&region, &truth, &all, true, "--mavlink-vision");
    let fix = ask(
        &mut ours,
        json!({"id": 1, "frame": frame, "time_usec": FRAME_TIME_USEC}),
    );
    let error = ask(
        &mut ours,
        json!({"id": 2, "frame": dir.path().join("none.png")}),
    );
    // Long enough for at least one more heartbeat.
    std::thread::sleep(HEARTBEAT_WAIT);
    let summary = finish_ours(ours);
    let (messages, counts) = finish_vehicle(vehicle);

    assert_eq!(fix["confidence"]["accepted"], true, "{fix}");
    let m = &fix["mavlink"];
    assert_eq!(
        m["sent"],
        json!(["GPS_INPUT", "VISION_POSITION_ESTIMATE"]),
        "{fix}"
    );
    assert_eq!(m["time_usec"], FRAME_TIME_USEC);
    assert_eq!(m["time_source"], "request");
    // The pose is the vehicle's (the request gave none, nor did the command line).
    let pose = &m["pose"];
    let close = |v: &Value, want: f64| (v.as_f64().unwrap() - want).abs() < 1e-4;
    assert!(close(&pose["heading_deg"], YAW_DEG), "{pose}");
    assert!(close(&pose["pitch_deg"], PITCH_DEG), "{pose}");
    assert!(close(&pose["roll_deg"], -VEHICLE_ROLL_DEG), "{pose}");
    assert!(close(&pose["altitude_m"], RELATIVE_ALT_M), "{pose}");
    assert!(
        m["vehicle"]["attitude_age_ms"].as_f64().unwrap() <= 500.0,
        "{m}"
    );
    // Aligned from the vehicle's prior with the vehicle's pose: near the truth.
    let (lat, lon) = (fix["lat"].as_f64().unwrap(), fix["lon"].as_f64().unwrap());
    let (x, y) = (fix["x"].as_f64().unwrap(), fix["y"].as_f64().unwrap());
    let err = (x - truth.position.x).hypot(y - truth.position.y);
    println!(
        "fix {err:.2} m from the truth (prior 9.0 m off); latency {:.1} ms (send {:.3} ms; stages {}); truth {:.7},{:.7}",
        m["latency_ms"], m["send_ms"], fix["timings_ms"], truth_ll.lat, truth_ll.lon
    );
    assert!(err < 3.0, "{fix}");
    assert!(
        error["error"].as_str().unwrap().contains("none.png"),
        "{error}"
    );
    assert!(error.get("mavlink").is_none(), "{error}");

    // What pymavlink decoded: every frame MAVLink 2 with a good CRC, from us.
    for msg in &messages {
        assert_eq!(msg["mavlink2"], true, "{msg}");
        assert_eq!(msg["crc_ok"], true, "{msg}");
        assert_eq!(
            (msg["src_system"].as_u64(), msg["src_component"].as_u64()),
            (Some(1), Some(191))
        );
    }
    let of = |t: &str| -> Vec<&Value> {
        messages
            .iter()
            .filter(|m| m["type"] == t)
            .map(|m| &m["fields"])
            .collect()
    };
    let gps = of("GPS_INPUT");
    assert_eq!(gps.len(), 1, "one accepted fix, one GPS_INPUT: {counts}");
    let g = gps[0];
    let deg = |v: &Value| v.as_i64().unwrap() as f64 / 1e7;
    assert!((deg(&g["lat"]) - lat).abs() <= 1e-7, "{g} vs {lat}");
    assert!((deg(&g["lon"]) - lon).abs() <= 1e-7, "{g} vs {lon}");
    assert_eq!(g["horiz_accuracy"], 1.5);
    assert_eq!(g["vert_accuracy"], 8.0);
    assert_eq!(g["hdop"], 1.5);
    assert_eq!(g["time_usec"], FRAME_TIME_USEC);
    let (week, week_ms) = gps_week_ms(FRAME_TIME_USEC);
    assert_eq!(
        (g["time_week"].as_u64(), g["time_week_ms"].as_u64()),
        (Some(week), Some(week_ms))
    );
    assert_eq!(g["fix_type"], 3);
    assert_eq!(g["satellites_visible"], 10);
    assert!((g["alt"].as_f64().unwrap() - ALT_MSL_M).abs() < 1e-3, "{g}");
    // Velocity not measured: VEL_HORIZ | VEL_VERT | SPEED_ACCURACY ignored.
    assert_eq!(g["ignore_flags"], 8 | 16 | 32);
    let vision = of("VISION_POSITION_ESTIMATE");
    assert_eq!(vision.len(), 1);
    let v = vision[0];
    assert_eq!(v["usec"], FRAME_TIME_USEC);
    assert_eq!(
        (v["x"].as_f64(), v["y"].as_f64()),
        (Some(0.0), Some(0.0)),
        "first fix is the origin"
    );
    assert!(
        (v["z"].as_f64().unwrap() + RELATIVE_ALT_M).abs() < 1e-3,
        "{v}"
    );
    assert_eq!(v["covariance"][0], 2.25);
    let beats = of("HEARTBEAT");
    assert!(beats.len() >= 2, "{counts}");
    for b in &beats {
        assert_eq!(b["type"], 18, "MAV_TYPE_ONBOARD_CONTROLLER: {b}");
        assert_eq!(b["autopilot"], 8, "MAV_AUTOPILOT_INVALID: {b}");
    }
    // The garbage before the stream: the NaN yaw refused, the bad-CRC frame
    // skipped, and the link went on (the pose above is the vehicle's).
    assert!(summary.contains("1 fixes sent, 0 not sent"), "{summary}");
    assert!(summary.contains(" 1 refused"), "{summary}");

    // Run 2: a rule no fix passes: the fix is printed, refused, and not sent.
    let never = rule_file(dir.path(), "never.json", json!({"min_peak": 1.0}));
    let (vehicle, mut ours) = link(&region, &truth, &never, false, "--mavlink-vision");
    let refused = ask(
        &mut ours,
        json!({"id": 3, "frame": frame, "time_usec": FRAME_TIME_USEC}),
    );
    // Our heartbeats keep coming after the answer; the vehicle hears at least one more.
    std::thread::sleep(HEARTBEAT_WAIT);
    let summary = finish_ours(ours);
    let (messages, counts) = finish_vehicle(vehicle);
    assert_eq!(refused["confidence"]["accepted"], false, "{refused}");
    assert_eq!(refused["mavlink"]["sent"], json!([]), "{refused}");
    assert!(
        messages.iter().all(|m| m["type"] == "HEARTBEAT"),
        "{counts}"
    );
    assert!(messages.len() >= 2, "{counts}");
    assert!(summary.contains("0 fixes sent"), "{summary}");
}

/// North and east metres from `o` to `p` (lat, lon degrees) on the WGS84
/// ellipsoid's meridian and prime-vertical radii at `o`.
fn north_east_m(o: (f64, f64), p: (f64, f64)) -> (f64, f64) {
    let (a, f) = (6_378_137.0_f64, 1.0 / 298.257_223_563);
    let e2 = f * (2.0 - f);
    let w = (1.0 - e2 * o.0.to_radians().sin().powi(2)).sqrt();
    let north = (p.0 - o.0).to_radians() * a * (1.0 - e2) / w.powi(3);
    let east = (p.1 - o.1).to_radians() * a / w * o.0.to_radians().cos();
    (north, east)
}

/// A float field of pymavlink's JSON (non-finite ones arrive as strings).
fn float(v: &Value) -> f64 {
    match v {
        Value::String(s) => s.parse().unwrap_or_else(|_| panic!("not a float: {v}")),
        _ => v.as_f64().unwrap_or_else(|| panic!("not a float: {v}")),
    }
}

#[test]
// One attribute for both needs: two `ignore`s on one test are refused where
// neither is met.
#[cfg_attr(
    not(all(has_effnet_weights, has_pymavlink)),
    ignore = "needs cache/models/efficientnet-lite0.safetensors (tools/fetch-weights.sh) and pymavlink in cache/venv (tools/setup-mavlink.sh)"
)]
fn odometry_reaches_pymavlink_in_local_ned_with_the_fix_sigma() {
    let (fx, dir, region) = summer_region();
    // Two frames 12 m east and 8 m north of each other, a second apart.
    let truths = [
        camera_pose(&fx, 160.0, 150.0),
        camera_pose(&fx, 172.0, 142.0),
    ];
    let times = [FRAME_TIME_USEC, FRAME_TIME_USEC + 1_000_000];
    let all = accept_all(dir.path());
    let (vehicle, mut ours) = link(&region, &truths[0], &all, false, "--mavlink-odometry");
    let mut fixes = Vec::new();
    for (k, (truth, time)) in truths.iter().zip(times).enumerate() {
        let frame = dir.path().join(format!("frame{k}.png"));
        fx.frame(*truth).rgb.save(&frame).unwrap();
        // The first takes the vehicle's prior; the second gives its own, 6.4 m off.
        let mut request = json!({"id": k, "frame": frame, "time_usec": time});
        if k == 1 {
            request["prior"] = json!({"x": truth.position.x + 5.0, "y": truth.position.y - 4.0});
        }
        fixes.push(ask(&mut ours, request));
    }
    let summary = finish_ours(ours);
    let (messages, counts) = finish_vehicle(vehicle);

    for (fix, truth) in fixes.iter().zip(&truths) {
        assert_eq!(fix["confidence"]["accepted"], true, "{fix}");
        assert_eq!(
            fix["mavlink"]["sent"],
            json!(["GPS_INPUT", "ODOMETRY"]),
            "{fix}"
        );
        let (x, y) = (fix["x"].as_f64().unwrap(), fix["y"].as_f64().unwrap());
        let err = (x - truth.position.x).hypot(y - truth.position.y);
        assert!(err < 3.0, "{err} m off: {fix}");
    }
    assert!(summary.contains("2 fixes sent, 0 not sent"), "{summary}");
    for msg in &messages {
        assert_eq!(
            (&msg["mavlink2"], &msg["crc_ok"]),
            (&json!(true), &json!(true)),
            "{msg}"
        );
    }
    let odometry: Vec<&Value> = messages
        .iter()
        .filter(|m| m["type"] == "ODOMETRY")
        .map(|m| &m["fields"])
        .collect();
    assert_eq!(odometry.len(), 2, "{counts}");
    assert_eq!(counts.get("VISION_POSITION_ESTIMATE"), None, "{counts}");
    let ll = |f: &Value| (f["lat"].as_f64().unwrap(), f["lon"].as_f64().unwrap());
    let origin = ll(&fixes[0]);
    for (k, o) in odometry.iter().enumerate() {
        assert_eq!(o["time_usec"], times[k], "the frame's time: {o}");
        assert_eq!(o["frame_id"], 1, "MAV_FRAME_LOCAL_NED: {o}");
        assert_eq!(o["child_frame_id"], 12, "MAV_FRAME_BODY_FRD: {o}");
        assert_eq!(o["estimator_type"], 2, "MAV_ESTIMATOR_TYPE_VISION: {o}");
        // North/east of this fix from the first one (the origin), down = −height.
        let (north, east) = north_east_m(origin, ll(&fixes[k]));
        assert!(
            (float(&o["x"]) - north).abs() < 0.01,
            "{o} vs north {north}"
        );
        assert!((float(&o["y"]) - east).abs() < 0.01, "{o} vs east {east}");
        assert!((float(&o["z"]) + RELATIVE_ALT_M).abs() < 1e-3, "{o}");
        // Covariance: σ² = 1.5² on x and y, 8² on z, the echoed angles' 1 rad².
        let cov: Vec<f64> = o["pose_covariance"]
            .as_array()
            .unwrap()
            .iter()
            .map(float)
            .collect();
        assert_eq!((cov[0], cov[6], cov[11]), (2.25, 2.25, 64.0), "{o}");
        assert_eq!((cov[15], cov[18], cov[20]), (1.0, 1.0, 1.0), "{o}");
        assert_eq!(cov[1], 0.0, "{o}");
        // No velocity measured: NaN speeds and an unknown velocity covariance.
        assert!(
            float(&o["vx"]).is_nan() && float(&o["yawspeed"]).is_nan(),
            "{o}"
        );
        assert!(float(&o["velocity_covariance"][0]).is_nan(), "{o}");
        // The attitude is the vehicle's (yaw 30°, pitch 4°, roll 3°), as a quaternion.
        let q: Vec<f64> = o["q"].as_array().unwrap().iter().map(float).collect();
        let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let pitch = (2.0 * (w * y - z * x)).asin();
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        for (got, want) in [(yaw, YAW_DEG), (pitch, PITCH_DEG), (roll, VEHICLE_ROLL_DEG)] {
            assert!(
                (got.to_degrees() - want).abs() < 1e-3,
                "{o}: {got} vs {want}"
            );
        }
    }
    // The second fix lies where the second frame was: 8 m north, 12 m east.
    let (x1, y1) = (float(&odometry[1]["x"]), float(&odometry[1]["y"]));
    assert!((x1 - 8.0).hypot(y1 - 12.0) < 4.0, "({x1}, {y1})");
}

#[test]
fn odometry_and_vision_are_one_choice() {
    let (ok, stdout, stderr) = embedmatch(&[
        "align",
        "--field",
        "/nonexistent/field",
        "--stream",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--mavlink-vision",
        "--mavlink-odometry",
    ]);
    assert!(!ok && stdout.is_empty(), "{stdout}");
    assert!(
        stderr.contains("--mavlink-odometry") && stderr.contains("cannot be used with"),
        "{stderr}"
    );
    // Without --mavlink it is refused too.
    let (ok, _, stderr) = embedmatch(&["align", "--field", "f", "--stream", "--mavlink-odometry"]);
    assert!(
        !ok && stderr.contains("required arguments were not provided"),
        "{stderr}"
    );
}

#[test]
fn bad_endpoints_fail_at_start_with_one_line() {
    for (endpoint, says) in [
        ("udpout:nohost:1", "cannot resolve host \"nohost\""),
        ("serial:/nonexistent:57600", "cannot open /nonexistent"),
        ("tcp:127.0.0.1:5760", "unknown scheme \"tcp\""),
        ("serial:/dev/ttyS0:1234", "baud rate 1234"),
    ] {
        let (ok, stdout, stderr) = embedmatch(&[
            "align",
            "--field",
            "/nonexistent/field",
            "--stream",
            "--mavlink",
            endpoint,
        ]);
        assert!(!ok && stdout.is_empty(), "{endpoint}: {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{endpoint}: {stderr}");
        assert!(
            stderr.starts_with("error: MAVLink endpoint") && stderr.contains(says),
            "{endpoint}: {stderr}"
        );
    }
    // --mavlink belongs to the stream.
    let (ok, _, stderr) = embedmatch(&[
        "align",
        "--field",
        "f",
        "--frame",
        "a.png",
        "--mavlink",
        "udpout:127.0.0.1:9",
    ]);
    assert!(!ok && stderr.contains("give --stream too"), "{stderr}");
}

//! The MAVLink link against a vehicle played by a plain UDP socket on the
//! loopback: our heartbeat arrives framed as MAVLink 2; garbage, a frame with a
//! bad CRC, NaN angles and a stranger's datagrams do not reach the pose, and
//! the link goes on to use the next good ATTITUDE.

use embedmatch_online::mavlink::{CameraMount, Identity, Link};
use mavlink::dialects::common::{MavMessage, MavType, ATTITUDE_DATA};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(5);

fn vehicle_frame(msg: &MavMessage, sequence: u8) -> Vec<u8> {
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence,
    };
    let mut out = Vec::new();
    mavlink::write_v2_msg(&mut out, header, msg).unwrap();
    out
}

fn attitude(boot_ms: u32, yaw: f32) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: boot_ms,
        yaw,
        ..Default::default()
    })
}

/// Waits for our first datagram; returns where it came from and its message.
fn first_heartbeat(vehicle: &UdpSocket) -> (SocketAddr, MavHeader, MavMessage) {
    vehicle.set_read_timeout(Some(WAIT)).unwrap();
    let mut buf = [0u8; 2048];
    let (n, from) = vehicle
        .recv_from(&mut buf)
        .expect("no heartbeat within 5 s");
    let mut reader = MavlinkReader::new(&buf[..n]);
    let (header, msg) = reader
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .expect("our datagram is one MAVLink 2 frame");
    (from, header, msg)
}

fn heading_within(link: &Link, want_deg: f64) -> Option<f64> {
    let start = Instant::now();
    while start.elapsed() < WAIT {
        let h = link
            .vehicle()
            .pose_at(Instant::now(), CameraMount::Body)
            .heading_deg;
        if h.is_some_and(|h| (h - want_deg).abs() < 1e-3) {
            return h;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

#[test]
fn bad_bytes_and_values_are_skipped_and_the_next_good_attitude_is_used() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = vehicle.local_addr().unwrap().port();
    let link = Link::open(&format!("udpout:127.0.0.1:{port}"), Identity::default()).unwrap();

    let (ours, header, msg) = first_heartbeat(&vehicle);
    assert_eq!((header.system_id, header.component_id), (1, 191));
    let MavMessage::HEARTBEAT(hb) = msg else {
        panic!("first message is not a heartbeat: {msg:?}")
    };
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);

    // Garbage, a bad CRC, a NaN yaw: none may become the pose.
    let garbage: Vec<u8> = (0..600u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 7) as u8)
        .collect();
    vehicle.send_to(&garbage, ours).unwrap();
    let mut bad_crc = vehicle_frame(&attitude(10, 1.0), 0);
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xFF;
    vehicle.send_to(&bad_crc, ours).unwrap();
    vehicle
        .send_to(&vehicle_frame(&attitude(11, f32::NAN), 1), ours)
        .unwrap();
    // A good ATTITUDE from another address is not the vehicle's.
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    stranger
        .send_to(&vehicle_frame(&attitude(12, 2.0), 2), ours)
        .unwrap();
    // The vehicle's next good message is used.
    vehicle
        .send_to(&vehicle_frame(&attitude(13, 0.5), 3), ours)
        .unwrap();

    let want = 0.5f64.to_degrees();
    let got = heading_within(&link, want);
    assert!(
        got.is_some(),
        "the good ATTITUDE was not used: {:?}",
        link.counts()
    );
    let c = link.counts();
    assert_eq!(c.refused, 1, "the NaN yaw: {c:?}");
    // Neither the bad-CRC frame nor the stranger's reached the state.
    assert_eq!(c.used, 1, "only the last ATTITUDE: {c:?}");
    // Still alive: more heartbeats come.
    let (_, _, again) = first_heartbeat(&vehicle);
    assert!(matches!(again, MavMessage::HEARTBEAT(_)), "{again:?}");
}

#[test]
fn a_bad_endpoint_is_refused_at_open_with_its_name() {
    for (endpoint, says) in [
        (
            "udpout:nohost.invalid:1",
            "cannot resolve host \"nohost.invalid\"",
        ),
        ("serial:/nonexistent:57600", "cannot open /nonexistent"),
        ("serial:/dev/null:57600", "not a serial port"),
        ("udpin:127.0.0.1:notaport", "port \"notaport\""),
    ] {
        let e = Link::open(endpoint, Identity::default())
            .err()
            .unwrap_or_else(|| panic!("{endpoint} opened"))
            .to_string();
        assert!(e.contains(endpoint) && e.contains(says), "{endpoint}: {e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}

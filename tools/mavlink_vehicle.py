#!/usr/bin/env python3
"""A MAVLink 2 vehicle end for `embedmatch align --stream --mavlink`, built on
pymavlink (the reference Python implementation), for tests on the loopback.

It listens on a UDP port, and once our end has spoken (its heartbeat) streams
ATTITUDE and GLOBAL_POSITION_INT back at --rate-hz, as an autopilot does. Every
message it receives is decoded by pymavlink, its framing (MAVLink 2 magic 0xFD)
and CRC (X.25 over the frame with the message's CRC extra) are checked again
here, and it is printed as one JSON line:

  {"event": "listening", "port": P}            first, with the bound port
  {"event": "peer", "address": "..."}          our end heard
  {"event": "streaming"}                       the first ATTITUDE sent
  {"event": "message", "type": "GPS_INPUT", "src_system": 1,
   "src_component": 191, "mavlink2": true, "crc_ok": true, "fields": {...}}
  {"event": "bad_data", "reason": "..."}       bytes pymavlink could not decode
  {"event": "done", "counts": {"GPS_INPUT": n, ...}}

With --garbage it first sends our end what a broken link delivers: random
bytes, an ATTITUDE whose CRC is wrong, and an ATTITUDE with a NaN yaw.
It stops when its stdin closes or after --timeout-s, whichever is first.
"""

import argparse
import json
import math
import os
import random
import select
import socket
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402


def emit(obj):
    print(json.dumps(obj, allow_nan=True), flush=True)


class Sink:
    """pymavlink writes packed frames to a file; this one sends them."""

    def __init__(self, sock):
        self.sock = sock
        self.peer = None

    def write(self, buf):
        if self.peer is not None:
            self.sock.sendto(bytes(buf), self.peer)


def check_frame(msg):
    """MAVLink 2 framing and the CRC, recomputed from the raw frame."""
    buf = bytes(msg.get_msgbuf())
    v2 = len(buf) > 10 and buf[0] == 0xFD
    if not v2:
        return False, False
    payload_len = buf[1]
    signed = buf[2] & 0x01
    end = 10 + payload_len
    crc = x25crc(buf[1:end])
    crc.accumulate(bytes([msg.crc_extra]))
    sent = buf[end] | (buf[end + 1] << 8)
    return True, crc.crc == sent and len(buf) == end + 2 + (13 if signed else 0)


def jsonable(fields):
    """Fields as strict JSON: bytes as lists, non-finite floats (also inside
    arrays, such as ODOMETRY's unknown velocity covariance) as strings."""

    def value(v):
        if isinstance(v, (bytes, bytearray)):
            return list(v)
        if isinstance(v, (list, tuple)):
            return [value(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return v

    return {k: value(v) for k, v in fields.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default="127.0.0.1:0", help="HOST:PORT (port 0: any free one)")
    ap.add_argument("--system-id", type=int, default=1)
    ap.add_argument("--yaw-deg", type=float, default=0.0)
    ap.add_argument("--pitch-deg", type=float, default=0.0)
    ap.add_argument("--roll-deg", type=float, default=0.0)
    ap.add_argument("--lat", type=float, required=True)
    ap.add_argument("--lon", type=float, required=True)
    ap.add_argument("--alt-msl-m", type=float, default=300.0)
    ap.add_argument("--relative-alt-m", type=float, default=100.0)
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--garbage", action="store_true")
    ap.add_argument("--timeout-s", type=float, default=60.0)
    a = ap.parse_args()

    host, port = a.listen.rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, int(port)))
    emit({"event": "listening", "port": sock.getsockname()[1]})

    sink = Sink(sock)
    mav = mavlink2.MAVLink(sink, srcSystem=a.system_id, srcComponent=1)
    mav.robust_parsing = True
    parser = mavlink2.MAVLink(None, srcSystem=a.system_id, srcComponent=1)
    parser.robust_parsing = True

    counts = {}
    start = time.monotonic()
    next_send = None
    stdin_open = True
    streaming = False
    while time.monotonic() - start < a.timeout_s:
        waits = [sock] + ([sys.stdin] if stdin_open else [])
        ready, _, _ = select.select(waits, [], [], 0.01)
        if sys.stdin in ready:
            if not sys.stdin.readline():
                stdin_open = False
                # Drain what is still in flight, then stop.
                a.timeout_s = min(a.timeout_s, time.monotonic() - start + 0.3)
        if sock in ready:
            data, addr = sock.recvfrom(65536)
            if sink.peer is None:
                sink.peer = addr
                emit({"event": "peer", "address": "%s:%d" % addr})
                if a.garbage:
                    send_garbage(sock, addr, mav)
                next_send = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    counts["BAD_DATA"] = counts.get("BAD_DATA", 0) + 1
                    emit({"event": "bad_data", "reason": str(msg.reason)})
                    continue
                v2, crc_ok = check_frame(msg)
                counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
                emit({
                    "event": "message",
                    "type": msg.get_type(),
                    "src_system": msg.get_srcSystem(),
                    "src_component": msg.get_srcComponent(),
                    "mavlink2": v2,
                    "crc_ok": crc_ok,
                    "fields": jsonable(msg.to_dict()),
                })
        if next_send is not None and time.monotonic() >= next_send:
            boot_ms = int((time.monotonic() - start) * 1000)
            mav.attitude_send(boot_ms, math.radians(a.roll_deg), math.radians(a.pitch_deg),
                              math.radians(a.yaw_deg), 0.0, 0.0, 0.0)
            mav.global_position_int_send(boot_ms, round(a.lat * 1e7), round(a.lon * 1e7),
                                         round(a.alt_msl_m * 1000), round(a.relative_alt_m * 1000),
                                         0, 0, 0, 65535)
            if not streaming:
                streaming = True
                emit({"event": "streaming"})
            next_send += 1.0 / a.rate_hz
    emit({"event": "done", "counts": counts})


def send_garbage(sock, addr, mav):
    rng = random.Random(7)
    sock.sendto(bytes(rng.randrange(256) for _ in range(300)), addr)
    bad = bytearray(mavlink2.MAVLink_attitude_message(1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0).pack(mav))
    bad[-1] ^= 0xFF
    sock.sendto(bytes(bad), addr)
    nan = mavlink2.MAVLink_attitude_message(2, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0).pack(mav)
    sock.sendto(bytes(nan), addr)


if __name__ == "__main__":
    main()

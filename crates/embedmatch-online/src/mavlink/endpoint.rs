//! The link's address as the user writes it: `udpout:HOST:PORT` (we send to the
//! vehicle's port), `udpin:HOST:PORT` (we listen; replies go to whoever spoke
//! last) or `serial:DEVICE:BAUD`. The spelling follows MAVProxy and pymavlink, so
//! that one address works in both.

use super::MavlinkError;

/// Longest endpoint text accepted: an address, not a document.
pub const MAX_ENDPOINT_CHARS: usize = 512;

/// Baud rates a serial link may use (the POSIX and Linux termios rates that
/// autopilot telemetry ports offer).
pub const SERIAL_BAUDS: [u32; 12] = [
    9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 921_600, 1_000_000,
    1_500_000, 2_000_000,
];

/// A parsed endpoint; nothing is resolved or opened yet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// Send to `host:port` from an ephemeral local port, and hear its replies.
    UdpOut { host: String, port: u16 },
    /// Listen on `host:port`.
    UdpIn { host: String, port: u16 },
    /// A serial device at a baud rate, 8N1, raw.
    Serial { device: String, baud: u32 },
}

impl Endpoint {
    /// Parses `text`; the error names the text and what is wrong with it.
    pub fn parse(text: &str) -> Result<Endpoint, MavlinkError> {
        let bad = |what: String| MavlinkError::Endpoint {
            endpoint: shorten(text),
            what,
        };
        if text.chars().count() > MAX_ENDPOINT_CHARS {
            return Err(bad(format!("longer than {MAX_ENDPOINT_CHARS} characters")));
        }
        let (scheme, rest) = text.split_once(':').ok_or_else(|| {
            bad("not udpout:HOST:PORT, udpin:HOST:PORT or serial:DEVICE:BAUD".into())
        })?;
        let (head, tail) = rest.rsplit_once(':').ok_or_else(|| {
            bad(format!(
                "{scheme}: needs two parts after the scheme ({})",
                usage(scheme)
            ))
        })?;
        match scheme {
            "udpout" | "udpin" => {
                let host = head.trim_start_matches('[').trim_end_matches(']');
                if host.is_empty() {
                    return Err(bad(format!("no host ({})", usage(scheme))));
                }
                let port: u16 = tail
                    .parse()
                    .map_err(|_| bad(format!("port {tail:?} is not a number in 0..=65535")))?;
                if scheme == "udpout" && port == 0 {
                    return Err(bad("udpout needs the vehicle's port, not 0".into()));
                }
                let host = host.to_string();
                Ok(if scheme == "udpout" {
                    Endpoint::UdpOut { host, port }
                } else {
                    Endpoint::UdpIn { host, port }
                })
            }
            "serial" => {
                if head.is_empty() {
                    return Err(bad(format!("no device ({})", usage(scheme))));
                }
                let baud: u32 = tail
                    .parse()
                    .map_err(|_| bad(format!("baud rate {tail:?} is not a number")))?;
                if !SERIAL_BAUDS.contains(&baud) {
                    return Err(bad(format!(
                        "baud rate {baud} is not one of {SERIAL_BAUDS:?}"
                    )));
                }
                Ok(Endpoint::Serial {
                    device: head.to_string(),
                    baud,
                })
            }
            other => Err(bad(format!(
                "unknown scheme {other:?}: use udpout, udpin or serial"
            ))),
        }
    }
}

fn usage(scheme: &str) -> &'static str {
    match scheme {
        "serial" => "serial:DEVICE:BAUD",
        "udpin" => "udpin:HOST:PORT",
        _ => "udpout:HOST:PORT",
    }
}

/// The endpoint as error messages quote it: at most 80 characters.
pub(super) fn shorten(text: &str) -> String {
    if text.chars().count() <= 80 {
        text.to_string()
    } else {
        format!("{}…", text.chars().take(80).collect::<String>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_schemes_parse() {
        assert_eq!(
            Endpoint::parse("udpout:127.0.0.1:14550").unwrap(),
            Endpoint::UdpOut {
                host: "127.0.0.1".into(),
                port: 14550
            }
        );
        assert_eq!(
            Endpoint::parse("udpin:[::1]:0").unwrap(),
            Endpoint::UdpIn {
                host: "::1".into(),
                port: 0
            }
        );
        assert_eq!(
            Endpoint::parse("serial:/dev/ttyACM0:57600").unwrap(),
            Endpoint::Serial {
                device: "/dev/ttyACM0".into(),
                baud: 57600
            }
        );
    }

    #[test]
    fn bad_endpoints_say_what_is_wrong() {
        for (text, says) in [
            ("tcp:1.2.3.4:5760", "unknown scheme \"tcp\""),
            ("udpout:host", "needs two parts"),
            ("udpout::14550", "no host"),
            ("udpout:h:99999", "port \"99999\""),
            ("udpout:h:0", "not 0"),
            ("serial:/dev/ttyS0:12345", "baud rate 12345"),
            ("serial::57600", "no device"),
            ("nothing", "not udpout"),
        ] {
            let e = Endpoint::parse(text).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains(text), "{text}: {e}");
        }
        let long = format!("udpout:{}:1", "h".repeat(600));
        let e = Endpoint::parse(&long).unwrap_err().to_string();
        assert!(e.contains("longer than 512") && e.len() < 200, "{e}");
    }
}

//! A serial port opened raw (8N1, no flow control, no echo) at a baud rate, with
//! reads that return after a short wait so the reader thread can stop. Done with
//! termios directly: the serial crates pull in libudev for port discovery, which
//! a companion computer does not need.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;

/// A read waits at most this long for a byte (termios VTIME, tenths of a second).
const READ_WAIT_DECISECONDS: libc::cc_t = 2;

/// Opens `device` raw at `baud`. A path that is not a terminal is refused
/// ("not a serial port"), so that a typo naming a regular file is not read.
pub fn open_serial(device: &str, baud: u32) -> io::Result<File> {
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(libc::O_NOCTTY)
        .open(device)?;
    let fd = file.as_raw_fd();
    let speed = speed_constant(baud)
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, format!("baud rate {baud}")))?;
    // SAFETY: `fd` is an open descriptor owned by `file` for the whole block, and
    // `tio` is a plain C struct that tcgetattr fills before it is read.
    unsafe {
        let mut tio: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(fd, &mut tio) != 0 {
            let e = io::Error::last_os_error();
            return Err(if e.raw_os_error() == Some(libc::ENOTTY) {
                io::Error::new(io::ErrorKind::InvalidInput, "not a serial port")
            } else {
                e
            });
        }
        libc::cfmakeraw(&mut tio);
        tio.c_cflag |= libc::CLOCAL | libc::CREAD;
        tio.c_cflag &= !(libc::CRTSCTS | libc::CSTOPB | libc::PARENB);
        tio.c_cc[libc::VMIN] = 0;
        tio.c_cc[libc::VTIME] = READ_WAIT_DECISECONDS;
        if libc::cfsetispeed(&mut tio, speed) != 0
            || libc::cfsetospeed(&mut tio, speed) != 0
            || libc::tcsetattr(fd, libc::TCSANOW, &tio) != 0
        {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(file)
}

fn speed_constant(baud: u32) -> Option<libc::speed_t> {
    Some(match baud {
        9_600 => libc::B9600,
        19_200 => libc::B19200,
        38_400 => libc::B38400,
        57_600 => libc::B57600,
        115_200 => libc::B115200,
        230_400 => libc::B230400,
        460_800 => libc::B460800,
        500_000 => libc::B500000,
        921_600 => libc::B921600,
        1_000_000 => libc::B1000000,
        1_500_000 => libc::B1500000,
        2_000_000 => libc::B2000000,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_listed_baud_has_a_termios_rate() {
        for b in super::super::endpoint::SERIAL_BAUDS {
            assert!(speed_constant(b).is_some(), "{b}");
        }
    }

    #[test]
    fn a_missing_device_and_a_plain_file_are_refused() {
        let e = open_serial("/nonexistent/ttyX", 57_600).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound);
        let e = open_serial("/dev/null", 57_600).unwrap_err();
        assert!(e.to_string().contains("not a serial port"), "{e}");
    }
}

//! Files at the edge: output that is complete or absent (a crash or a full disk
//! never leaves a half-written file under its final name), and input a user named,
//! opened so that a FIFO, a device or an oversized file is refused instead of read
//! without end.

use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

/// Writes `bytes` to a hidden temporary file beside `path` (named with this
/// process's id, so two writers of one path never share it), syncs it and
/// renames it into place.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let Some(file_name) = path.file_name() else {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{}: not a file path", path.display()),
        ));
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".partial-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    write_via_temporary(&tmp, path, bytes)
}

/// Writes `bytes` under `path` only if nothing is there yet, atomically: into a
/// temporary file beside it (see [`write_atomically`]), then hard-linked to `path`,
/// which fails rather than replace anything. Returns `false` (and writes nothing)
/// where `path` already exists. Several processes racing to create one file on a
/// shared file system (the shards of one prep run) thus agree on a single winner,
/// and a reader never sees the file half-written.
pub fn write_new_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<bool> {
    let Some(file_name) = path.file_name() else {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("{}: not a file path", path.display()),
        ));
    };
    if std::fs::symlink_metadata(path).is_ok() {
        return Ok(false);
    }
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(".partial-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let mut f = create_new_refusing_links(&tmp)?;
    let written = f.write_all(bytes).and_then(|()| f.sync_all());
    drop(f);
    let linked = written.and_then(|()| match std::fs::hard_link(&tmp, path) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(false),
        Err(e) => Err(e),
    });
    let _ = std::fs::remove_file(&tmp);
    linked
}

/// Writes `bytes` to the new file `tmp` (refusing a link or anything else planted
/// under that name, see [`create_new_refusing_links`]), syncs it and renames it to
/// `path`. The rename replaces `path` itself, never what a link there points to.
/// On failure a `tmp` this call created is removed; a refused one is left alone.
pub fn write_via_temporary(tmp: &Path, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = create_new_refusing_links(tmp)?;
    let result = f
        .write_all(bytes)
        .and_then(|()| f.sync_all())
        .and_then(|()| std::fs::rename(tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    result
}

/// Opens a file a user or a request named, for reading at most `max_bytes`.
///
/// A name can point anywhere: at a FIFO (whose open or read blocks forever), a
/// device such as `/dev/zero` (endless), a directory, or a file far larger than
/// anything the caller can legitimately read. The file is opened without blocking
/// (`O_NONBLOCK`, which only matters for FIFOs and devices), checked on the open
/// descriptor (so a rename in between cannot swap it) to be a regular file of at
/// most `max_bytes`, and returned with its length. Errors are `io::Error`s so that
/// each caller keeps its own error type: a non-regular file is `InvalidInput`, an
/// over-large one `FileTooLarge`, a missing one `NotFound` as usual.
pub fn open_regular_capped(path: &Path, max_bytes: u64) -> std::io::Result<(File, u64)> {
    let file = open_nonblocking(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("not a regular file ({})", file_kind(&meta.file_type())),
        ));
    }
    if meta.len() > max_bytes {
        return Err(too_large(meta.len(), max_bytes));
    }
    Ok((file, meta.len()))
}

/// Reads a whole user-named regular file of at most `max_bytes` (see
/// [`open_regular_capped`]). The read itself is capped too, so a file that grows
/// after the check still cannot exceed the limit.
pub fn read_regular_capped(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let (file, len) = open_regular_capped(path, max_bytes)?;
    let mut out = Vec::with_capacity(len as usize);
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut out)?;
    if out.len() as u64 > max_bytes {
        return Err(too_large(out.len() as u64, max_bytes));
    }
    Ok(out)
}

/// [`read_regular_capped`] for a text file.
pub fn read_text_capped(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    String::from_utf8(read_regular_capped(path, max_bytes)?)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.utf8_error()))
}

fn too_large(len: u64, max_bytes: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::FileTooLarge,
        format!("{len} bytes, more than the {max_bytes} allowed for it"),
    )
}

#[cfg(unix)]
fn open_nonblocking(path: &Path) -> std::io::Result<File> {
    use std::os::unix::fs::OpenOptionsExt;
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
}

#[cfg(not(unix))]
fn open_nonblocking(path: &Path) -> std::io::Result<File> {
    File::open(path)
}

/// What a non-regular file is, for the error that refuses it.
fn file_kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a directory"
    } else {
        "not a plain file"
    }
}

/// Creates `path` as a new regular file, refusing to follow or replace a symbolic
/// link planted under its name: an existing regular file is removed first (a
/// temporary file an interrupted writer left), anything else is an error.
/// `O_CREAT | O_EXCL` then fails on a link that appears in between.
pub fn create_new_refusing_links(path: &Path) -> std::io::Result<File> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "is a symbolic link; refusing to write through it",
            ))
        }
        Ok(m) if m.is_file() => std::fs::remove_file(path)?,
        Ok(m) => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("exists and is {}", file_kind(&m.file_type())),
            ))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_file_is_written_once_and_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.json");
        assert!(write_new_atomically(&path, b"first").unwrap());
        assert!(!write_new_atomically(&path, b"second").unwrap());
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        // A link planted under the name is left alone, not written through.
        let target = dir.path().join("elsewhere");
        let link = dir.path().join("linked.json");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert!(!write_new_atomically(&link, b"x").unwrap());
        assert!(!target.exists());
        // No temporary file is left beside them.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 2);
    }

    #[test]
    fn a_file_over_its_cap_is_refused_before_reading() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f");
        std::fs::write(&p, [7u8; 100]).unwrap();
        assert_eq!(read_regular_capped(&p, 100).unwrap().len(), 100);
        let e = read_regular_capped(&p, 99).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::FileTooLarge);
    }

    #[cfg(unix)]
    #[test]
    fn devices_and_directories_are_refused() {
        let e = read_regular_capped(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert_eq!(e.to_string(), "not a regular file (a character device)");
        let dir = tempfile::tempdir().unwrap();
        let e = read_regular_capped(dir.path(), 1 << 20).unwrap_err();
        assert_eq!(e.to_string(), "not a regular file (a directory)");
    }

    #[cfg(unix)]
    #[test]
    fn a_planted_link_is_not_written_through() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target");
        std::fs::write(&target, b"keep").unwrap();
        let link = dir.path().join("x.partial");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        assert!(create_new_refusing_links(&link).is_err());
        assert_eq!(std::fs::read(&target).unwrap(), b"keep");
        std::fs::remove_file(&link).unwrap();
        std::fs::write(&link, b"stale").unwrap();
        create_new_refusing_links(&link).unwrap();
        assert_eq!(std::fs::read(&link).unwrap(), b"");
    }
}

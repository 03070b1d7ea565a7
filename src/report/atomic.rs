//! Atomic output files: written to a temporary file beside the target, flushed to disk, then
//! renamed over it, so that an interrupted run (Ctrl-C, a killed job, a full disk) leaves
//! either the previous file or the complete new one, never a truncated one.
//!
//! The temporary name is unique to the process and the write (two commands writing the same
//! path never share one), fits the file system's 255-byte name limit whatever the
//! target's name (#19), and only a regular file is ever replaced: a symlink, a device node, a
//! pipe or a directory at the path is refused, not renamed over (#1).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Bytes of the target's name kept in its temporary and lock names: with the dot, the
/// process id, a counter and the suffix they stay within the 255 bytes of a file name.
pub const NAME_PREFIX_BYTES: usize = 180;

/// The longest prefix of `name` of at most [`NAME_PREFIX_BYTES`] bytes that ends on a
/// character boundary, followed by a hash of the whole name when it was cut (so that two
/// long names with one prefix get different temporary and lock names).
pub fn short_name(name: &str) -> String {
    if name.len() <= NAME_PREFIX_BYTES {
        return name.to_string();
    }
    let mut end = NAME_PREFIX_BYTES;
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}~{}", &name[..end], super::checksum_hex(name.as_bytes()))
}

/// The file name of `path` as text (lossy), empty when it has none.
fn file_name_text(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A temporary name for `path` while it is written: `.NAME.PID.N.tmp` in the same directory
/// (a rename is atomic only within one file system), unique to this process and this write.
pub fn temporary_path(path: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(
        ".{}.{}.{n}.tmp",
        short_name(&file_name_text(path)),
        std::process::id()
    ))
}

/// Whether `entry` (a file name in the target's directory) is a temporary file of a write of
/// `target` (a file name): what an interrupted [`write_atomic`] leaves.
pub fn is_temporary_of(entry: &str, target: &str) -> bool {
    let prefix = format!(".{}.", short_name(target));
    entry
        .strip_prefix(&prefix)
        .and_then(|rest| rest.strip_suffix(".tmp"))
        .and_then(|mid| mid.split_once('.'))
        .is_some_and(|(pid, n)| {
            !pid.is_empty()
                && !n.is_empty()
                && pid.bytes().all(|b| b.is_ascii_digit())
                && n.bytes().all(|b| b.is_ascii_digit())
        })
}

/// `Ok` when nothing is at `path` or a regular file is (which a write may replace); an
/// `InvalidInput` error naming what is there otherwise. A symlink is refused, not followed:
/// renaming over it would replace the link and leave its target as it was.
pub fn check_replaceable(path: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
        Ok(meta) if meta.file_type().is_file() => Ok(()),
        Ok(meta) => Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "{} is {}, not a regular file; it is never replaced (name a file)",
                path.display(),
                file_kind(&meta.file_type())
            ),
        )),
    }
}

/// What a file type is, in words, for messages.
pub fn file_kind(t: &std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_block_device() || t.is_char_device() {
            return "a device";
        }
        if t.is_fifo() {
            return "a named pipe";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a directory"
    } else if t.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

/// Writes `path` atomically with the contents that `fill` writes into a buffered writer. On
/// any error the temporary file is removed and `path` is left as it was. Only a regular file
/// (or nothing) at `path` is replaced ([`check_replaceable`]); the replaced file's permissions
/// are kept (a read-only file stays read-only).
pub fn write_atomic<F>(path: &Path, fill: F) -> std::io::Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
{
    check_replaceable(path)?;
    let tmp = temporary_path(path);
    let result = (|| {
        // create_new: a file of another writer at this name is never truncated.
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        if let Ok(meta) = std::fs::metadata(path) {
            file.set_permissions(meta.permissions())?;
        }
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        // Checked again just before the rename: something put at the path while this file
        // was written is not replaced either.
        check_replaceable(path)?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// [`write_atomic`] for bytes already in memory.
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dsmpc_atomic_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = scratch("fail");
        let p = dir.join("summary.json");
        write_atomic_bytes(&p, b"old").unwrap();
        let err = write_atomic(&p, |w| {
            w.write_all(b"half of the new")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(err.is_err());
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(left.len(), 1, "{left:?}");
        write_atomic_bytes(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_names_are_unique_short_and_recognized() {
        let long = "a".repeat(254);
        let p = Path::new("/x").join(&long);
        let (t1, t2) = (temporary_path(&p), temporary_path(&p));
        assert_ne!(t1, t2);
        let n1 = t1.file_name().unwrap().to_str().unwrap();
        assert!(n1.len() <= 255, "{}", n1.len());
        assert!(is_temporary_of(n1, &long));
        assert!(!is_temporary_of(n1, &"a".repeat(253)));
        let t = temporary_path(Path::new("summary.json"));
        assert!(is_temporary_of(
            t.file_name().unwrap().to_str().unwrap(),
            "summary.json"
        ));
        assert!(!is_temporary_of(".summary.json.tmp", "summary.json"));
        assert!(!is_temporary_of(".summary.json.x.1.tmp", "summary.json"));
        // Multi-byte characters are cut on a boundary.
        let wide = "é".repeat(127);
        assert!(short_name(&wide).len() <= NAME_PREFIX_BYTES + 17);
    }

    #[cfg(unix)]
    #[test]
    fn only_regular_files_are_replaced_and_their_mode_is_kept() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("kinds");
        let target = dir.join("target.csv");
        std::fs::write(&target, b"target").unwrap();
        let link = dir.join("link.csv");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let err = write_atomic_bytes(&link, b"new").unwrap_err();
        assert!(err.to_string().contains("a symbolic link"), "{err}");
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"target");
        let sub = dir.join("sub");
        std::fs::create_dir(&sub).unwrap();
        assert!(write_atomic_bytes(&sub, b"x")
            .unwrap_err()
            .to_string()
            .contains("a directory"));
        let ro = dir.join("ro.csv");
        std::fs::write(&ro, b"old").unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
        write_atomic_bytes(&ro, b"new").unwrap();
        assert_eq!(std::fs::read(&ro).unwrap(), b"new");
        let mode = std::fs::metadata(&ro).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o444);
        let _ = std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o644));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

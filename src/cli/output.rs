//! The one path by which a command claims the files it writes: before
//! any work, each output is checked (nothing or a regular file at the path, replaced only with
//! `--force`), locked against a second command writing the same path, and compared with the
//! command's inputs and its other outputs. The write itself is `report::write_atomic`.

use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::Context;

/// The error of a refused output or input path: invalid input (exit 2), naming the option.
pub(crate) fn refuse(option: &str, reason: String) -> anyhow::Error {
    dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
        key: option.into(),
        reason,
    })
    .into()
}

/// An exclusive lock on an output file's path, held for the command's life: the lock file
/// `.NAME.lock` beside it, removed again when the guard is dropped. The operating system
/// releases the lock when the process ends, also on a crash (the file may then remain, and
/// the next command takes it over).
#[derive(Debug)]
pub(crate) struct OutputLock {
    path: PathBuf,
    // Held for its lock; closed (and so unlocked) after the file is removed.
    _file: File,
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Removed while still locked: a command that opened the old file before the removal
        // finds, after its lock, that the path no longer names its file, and starts again.
        let _ = std::fs::remove_file(&self.path);
        if let Ok(mut held) = HELD_LOCKS.lock() {
            held.retain(|p| p != &self.path);
        }
    }
}

/// The lock files this process holds, for a second Ctrl-C, which ends the process at once
/// (no destructor runs): [`remove_held_locks`] removes them first, so an interrupted command
/// leaves no `.dsmpc.lock` behind.
static HELD_LOCKS: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Removes every lock file this process holds (before `std::process::exit`).
pub(crate) fn remove_held_locks() {
    if let Ok(held) = HELD_LOCKS.lock() {
        for p in held.iter() {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Takes the lock file `lp` (created if missing) for `option`; `busy` is the refusal when
/// another command holds it.
pub(crate) fn take_lock(
    lp: &Path,
    option: &str,
    busy: &dyn Fn() -> anyhow::Error,
) -> anyhow::Result<OutputLock> {
    // A few attempts: each failed one means another command removed its lock file between
    // our open and our lock, i.e. it just finished.
    for _ in 0..8 {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(lp)
            .with_context(|| format!("{option}: opening the lock file {}", lp.display()))?;
        match file.try_lock() {
            Ok(()) if same_file(&file, lp) => {
                if let Ok(mut held) = HELD_LOCKS.lock() {
                    held.push(lp.to_path_buf());
                }
                return Ok(OutputLock {
                    path: lp.to_path_buf(),
                    _file: file,
                });
            }
            Ok(()) => continue,
            Err(std::fs::TryLockError::WouldBlock) => return Err(busy()),
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(anyhow::Error::new(e).context(format!("locking {}", lp.display())))
            }
        }
    }
    Err(refuse(
        option,
        format!("could not take the lock {}", lp.display()),
    ))
}

/// The lock file of `path`: `.NAME.lock` in the same directory.
fn lock_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{}.lock", dsmpc::report::short_name(&name)))
}

/// Whether the open `file` is still the file at `path` (not removed or replaced meanwhile).
fn same_file(file: &File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = file;
        path.exists()
    }
}

/// Takes the lock of the output `path` named by `option`, or refuses when another command
/// holds it.
fn lock_output_file(path: &Path, option: &str) -> anyhow::Result<OutputLock> {
    let lp = lock_path(path);
    take_lock(&lp, option, &|| {
        refuse(
            option,
            format!(
                "{} is being written by another dsmpc command (lock {}); wait for it or name another file",
                path.display(),
                lp.display()
            ),
        )
    })
}

/// Claims the output file `path` of `option` before any work: refused when a directory, a
/// symlink, a device, a pipe or anything else but a regular file is there (even with
/// `force`: such a path is never replaced), or a regular file is there and not `force`; then
/// locked for the command's life.
pub(crate) fn claim_file(path: &Path, option: &str, force: bool) -> anyhow::Result<OutputLock> {
    if path.as_os_str().is_empty() {
        return Err(refuse(option, "is empty; name a file".into()));
    }
    if let Err(e) = dsmpc::report::check_replaceable(path) {
        return Err(refuse(option, e.to_string()));
    }
    let lock = lock_output_file(path, option)?;
    if path.exists() && !force {
        return Err(refuse(
            option,
            format!(
                "{} exists; pass --force to replace it or name another file",
                path.display()
            ),
        ));
    }
    Ok(lock)
}

/// Prepares the output directory `dir` of `option` (files are then claimed in it one by one):
/// refused when something other than a directory is there (a symlink to one included: the
/// files would land elsewhere), created otherwise.
pub(crate) fn prepare_dir(dir: &Path, option: &str) -> anyhow::Result<()> {
    if let Ok(meta) = std::fs::symlink_metadata(dir) {
        if !meta.is_dir() {
            return Err(refuse(
                option,
                format!(
                    "{} is {}, not a directory",
                    dir.display(),
                    dsmpc::report::file_kind(&meta.file_type())
                ),
            ));
        }
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| refuse(option, format!("cannot create {}: {e}", dir.display())))
}

/// The identity of a path for comparisons: the file's device and inode when it exists (so
/// that a hard link or another spelling of one file is recognized), otherwise the absolute
/// path with its directory resolved.
#[derive(Debug, PartialEq, Eq)]
enum Identity {
    #[cfg(unix)]
    Inode(u64, u64),
    Path(PathBuf),
}

fn identity(path: &Path) -> Identity {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let Ok(m) = std::fs::metadata(path) {
            return Identity::Inode(m.dev(), m.ino());
        }
    }
    if let Ok(c) = std::fs::canonicalize(path) {
        return Identity::Path(c);
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let dir = std::fs::canonicalize(&parent).unwrap_or(parent);
    Identity::Path(match path.file_name() {
        Some(n) => dir.join(n),
        None => dir,
    })
}

/// Refuses an output that is one of the command's inputs or another of its outputs
/// (`identify data.csv --out data.csv --force` would replace the data; `--out f --merged f`
/// would keep only one of the two files). Each entry is (option, path).
pub(crate) fn refuse_overlaps(
    inputs: &[(&str, &Path)],
    outputs: &[(&str, &Path)],
) -> anyhow::Result<()> {
    let ins: Vec<_> = inputs.iter().map(|(o, p)| (o, p, identity(p))).collect();
    let outs: Vec<_> = outputs.iter().map(|(o, p)| (o, p, identity(p))).collect();
    for (i, (o, p, id)) in outs.iter().enumerate() {
        if let Some((io, ip, _)) = ins.iter().find(|(_, _, iid)| iid == id) {
            return Err(refuse(
                o,
                format!(
                    "{} is the input {io} {}; an output never replaces an input (name another file)",
                    p.display(),
                    ip.display()
                ),
            ));
        }
        if let Some((o2, p2, _)) = outs[..i].iter().find(|(_, _, id2)| id2 == id) {
            return Err(refuse(
                o,
                format!(
                    "{} is also the output {o2} {}; name two different files",
                    p.display(),
                    p2.display()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_claim_of_one_path_is_refused_until_the_first_ends() {
        let dir = std::env::temp_dir().join(format!("dsmpc_claim_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("data.csv");
        let first = claim_file(&p, "--out", false).unwrap();
        let err = claim_file(&p, "--out", true).unwrap_err().to_string();
        assert!(err.contains("another dsmpc command"), "{err}");
        drop(first);
        assert!(!lock_path(&p).exists());
        let again = claim_file(&p, "--out", false).unwrap();
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn overlapping_outputs_and_inputs_are_refused() {
        let dir = std::env::temp_dir().join(format!("dsmpc_overlap_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("data.csv");
        std::fs::write(&data, "run,step\n").unwrap();
        let other = dir.join(".").join("data.csv");
        let err = refuse_overlaps(&[("DATA", &data)], &[("--out", &other)])
            .unwrap_err()
            .to_string();
        assert!(err.contains("the input DATA"), "{err}");
        let new = dir.join("new.toml");
        let err = refuse_overlaps(&[], &[("--out", &new), ("--merged", &dir.join("new.toml"))])
            .unwrap_err()
            .to_string();
        assert!(err.contains("also the output --out"), "{err}");
        refuse_overlaps(&[("DATA", &data)], &[("--out", &new)]).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! The one way `sma` writes a file: whole or not at all.
//!
//! Every file the tool writes (policy, checkpoint, exported table, fitted
//! config, plot, JSON report, CSV) goes through [`AtomicFile`]: the bytes go
//! to a temporary file with a unique name in the target's directory, are
//! synced to disk, and the temporary file is then renamed over the target.
//! A crash, a kill or a full disk at any point leaves either the old file or
//! the new one, never a mix or a truncated file, and never touches a file
//! of the user's that happens to have a name like ours (the temporary name
//! is random, created exclusively).
//!
//! Targets that are not regular files (a directory, a device node such as
//! `/dev/null`, a FIFO, a socket) are refused with an error naming the path:
//! a rename would replace the node itself. A symbolic link to a regular file
//! is followed: the file it points at is replaced, the link stays.
//!
//! MCAP logs are written incrementally, not through this module (see
//! `sma_log::Log`), but their path is checked by [`check_target`] like
//! the rest (`log.rs`).

use std::fs::Permissions;
use std::io::{self, BufWriter, Write};
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::error::CliError;

/// The file mode of a new file (an existing target keeps its own).
const NEW_FILE_MODE: u32 = 0o644;

/// What kind of non-regular file `meta` is, for an error message.
fn kind(meta: &std::fs::Metadata) -> Option<&'static str> {
    let t = meta.file_type();
    if t.is_file() {
        None
    } else if t.is_dir() {
        Some("a directory")
    } else if t.is_char_device() || t.is_block_device() {
        Some("a device")
    } else if t.is_fifo() {
        Some("a FIFO")
    } else if t.is_socket() {
        Some("a socket")
    } else {
        Some("not a regular file")
    }
}

/// Where the bytes for `path` really go: the file a symbolic link points at,
/// or `path` itself. Errors if that is not a regular file or its directory
/// does not exist.
fn resolve(path: &Path) -> Result<PathBuf, CliError> {
    let name = path.display().to_string();
    let refuse = |what: &str| {
        CliError::io(
            &name,
            io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("is {what}; sma writes only regular files"),
            ),
        )
    };
    match std::fs::metadata(path) {
        Ok(meta) => {
            if let Some(what) = kind(&meta) {
                return Err(refuse(what));
            }
            std::fs::canonicalize(path).map_err(|e| CliError::io(&name, e))
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            if std::fs::symlink_metadata(path).is_ok() {
                return Err(refuse("a dangling symbolic link"));
            }
            if path.as_os_str().is_empty() || path.file_name().is_none() {
                return Err(refuse("not a file name"));
            }
            let dir = parent(path);
            match std::fs::metadata(&dir) {
                Ok(m) if m.is_dir() => Ok(path.to_path_buf()),
                Ok(_) => Err(CliError::io(
                    &name,
                    io::Error::new(
                        io::ErrorKind::NotADirectory,
                        format!("{} is not a directory", dir.display()),
                    ),
                )),
                Err(e) => Err(CliError::io(
                    &name,
                    io::Error::new(e.kind(), format!("directory {}: {e}", dir.display())),
                )),
            }
        }
        Err(e) => Err(CliError::io(&name, e)),
    }
}

/// The directory `path` lives in (`.` for a bare file name).
fn parent(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Checks, before any work starts, that `path` can be written: `-` (standard
/// output) always can; otherwise its directory exists and accepts a new file
/// (tried for real: a temporary file is created and removed), and the target
/// is a regular file or does not exist yet.
pub fn check_target(path: &Path) -> Result<(), CliError> {
    if is_stdout(path) {
        return Ok(());
    }
    let real = resolve(path)?;
    let probe = tempfile::Builder::new()
        .prefix(".sma-probe-")
        .tempfile_in(parent(&real))
        .map_err(|e| {
            CliError::io(
                path.display().to_string(),
                io::Error::new(
                    e.kind(),
                    format!("cannot write in {}: {e}", parent(&real).display()),
                ),
            )
        })?;
    drop(probe);
    Ok(())
}

/// Whether `path` means standard output.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// A file being written: it replaces its target only when
/// [`commit`](Self::commit) succeeds. Dropped without committing, it leaves
/// the target as it was and removes its temporary file.
pub struct AtomicFile {
    name: String,
    target: PathBuf,
    inner: BufWriter<tempfile::NamedTempFile>,
}

impl AtomicFile {
    /// Starts writing `path` (not `-`: see [`crate::output::Output`]).
    pub fn create(path: &Path) -> Result<Self, CliError> {
        let name = path.display().to_string();
        let target = resolve(path)?;
        let mode = std::fs::metadata(&target)
            .map(|m| m.permissions().mode() & 0o7777)
            .unwrap_or(NEW_FILE_MODE);
        let file_name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let prefix = format!(".{file_name}.");
        let tmp = tempfile::Builder::new()
            .prefix(&prefix)
            .suffix(".tmp")
            .permissions(Permissions::from_mode(mode))
            .tempfile_in(parent(&target))
            .map_err(|e| {
                CliError::io(
                    &name,
                    io::Error::new(
                        e.kind(),
                        format!("cannot create a file in {}: {e}", parent(&target).display()),
                    ),
                )
            })?;
        Ok(Self {
            name,
            target,
            inner: BufWriter::new(tmp),
        })
    }

    /// The name of the target, for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Flushes, syncs and renames the temporary file over the target, then
    /// syncs the directory so that the rename itself survives a power cut.
    pub fn commit(self) -> Result<(), CliError> {
        let name = self.name;
        let err = |e: io::Error| CliError::io(&name, e);
        let tmp = self.inner.into_inner().map_err(|e| err(e.into_error()))?;
        tmp.as_file().sync_all().map_err(err)?;
        tmp.persist(&self.target).map_err(|e| err(e.error))?;
        if let Ok(dir) = std::fs::File::open(parent(&self.target)) {
            // Not every file system can sync a directory; the data is safe either way.
            let _ = dir.sync_all();
        }
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.inner.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

/// Writes `bytes` to `path` atomically (`-` is standard output).
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes what `fill` produces to `path` atomically (`-` is standard
/// output). If `fill` fails, the target is left as it was.
pub fn write_with(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<(), CliError> {
    if is_stdout(path) {
        let mut out = io::stdout().lock();
        return fill(&mut out)
            .and_then(|()| out.flush())
            .map_err(|e| CliError::io(crate::output::STDOUT, e));
    }
    let mut file = AtomicFile::create(path)?;
    fill(&mut file).map_err(|e| CliError::io(file.name().to_string(), e))?;
    file.commit()
}

/// Lets `fill` write a temporary file (whose name ends in `suffix`, for a
/// library that picks the format by extension) in the target's directory,
/// then syncs it and renames it over `path`. If `fill` fails, the target is
/// left as it was and the temporary file is removed.
pub fn write_via_path(
    path: &Path,
    suffix: &str,
    fill: impl FnOnce(&Path) -> Result<(), CliError>,
) -> Result<(), CliError> {
    let name = path.display().to_string();
    let target = resolve(path)?;
    let tmp = tempfile::Builder::new()
        .prefix(".sma-")
        .suffix(suffix)
        .permissions(Permissions::from_mode(NEW_FILE_MODE))
        .tempfile_in(parent(&target))
        .map_err(|e| CliError::io(&name, e))?;
    fill(tmp.path())?;
    let file = std::fs::File::open(tmp.path()).map_err(|e| CliError::io(&name, e))?;
    file.sync_all().map_err(|e| CliError::io(&name, e))?;
    tmp.persist(&target)
        .map_err(|e| CliError::io(&name, e.error))?;
    Ok(())
}

/// Checks that every `(flag, path)` is writable and that no two name the
/// same file; a clash is a usage error naming both flags. A `--json` on
/// standard output moves the summary lines to standard error from here on
/// ([`crate::output::summaries_to_stderr`]): every command checks its
/// outputs before it prints anything.
pub fn check_outputs(outputs: &[(&str, &Path)]) -> Result<(), CliError> {
    let mut seen: Vec<(&str, PathBuf)> = Vec::new();
    for &(flag, path) in outputs {
        check_target(path).map_err(|e| match e {
            CliError::Io { path, source } => CliError::Usage(format!("{flag} {path}: {source}")),
            other => other,
        })?;
        if is_stdout(path) {
            // A report on standard output keeps it parseable: the human
            // summary lines go to standard error instead.
            if flag == "--json" {
                crate::output::summaries_to_stderr();
            }
            continue;
        }
        let key = same_file_key(path);
        if let Some((other, _)) = seen.iter().find(|(_, k)| *k == key) {
            return Err(CliError::Usage(format!(
                "{flag} {} and {other} name the same file; give each its own path",
                path.display()
            )));
        }
        seen.push((flag, key));
    }
    Ok(())
}

/// [`check_outputs`] for the output flags that were given.
pub fn check_flags(outputs: &[(&str, Option<&Path>)]) -> Result<(), CliError> {
    let given: Vec<(&str, &Path)> = outputs
        .iter()
        .filter_map(|&(flag, path)| path.map(|p| (flag, p)))
        .collect();
    check_outputs(&given)
}

/// Whether `a` and `b` name the same file (existing or not).
pub fn same_file(a: &Path, b: &Path) -> bool {
    !is_stdout(a) && !is_stdout(b) && same_file_key(a) == same_file_key(b)
}

/// A path that is equal for two names of one file, whether it exists yet
/// or not: the canonical directory joined with the file name (or the
/// canonical file, through links).
fn same_file_key(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    let dir = std::fs::canonicalize(parent(path)).unwrap_or_else(|_| parent(path));
    match path.file_name() {
        Some(n) => dir.join(n),
        None => dir,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp") || n.starts_with(".sma-probe-"))
            .collect()
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().expect("dir");
        let target = dir.path().join("policy.json");
        std::fs::write(&target, "old policy").expect("seed");
        let e = write_with(&target, |w| {
            w.write_all(b"half a new poli")?;
            Err(io::Error::other("disk full"))
        })
        .expect_err("the writer failed");
        assert!(e.to_string().contains("disk full"), "{e}");
        assert_eq!(
            std::fs::read_to_string(&target).expect("read"),
            "old policy"
        );
        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
        write(&target, b"new policy").expect("writes");
        assert_eq!(
            std::fs::read_to_string(&target).expect("read"),
            "new policy"
        );
        assert!(leftovers(dir.path()).is_empty());
    }

    #[test]
    fn an_uncommitted_file_never_replaces_the_target() {
        // What a kill between the first byte and the rename leaves behind.
        let dir = tempfile::tempdir().expect("dir");
        let target = dir.path().join("policy.json");
        std::fs::write(&target, "old").expect("seed");
        let mut f = AtomicFile::create(&target).expect("creates");
        f.write_all(&[b'x'; 100_000]).expect("writes");
        f.flush().expect("flushes");
        assert_eq!(std::fs::read_to_string(&target).expect("read"), "old");
        drop(f);
        assert_eq!(std::fs::read_to_string(&target).expect("read"), "old");
    }

    #[test]
    fn a_file_named_like_a_temporary_is_left_alone() {
        let dir = tempfile::tempdir().expect("dir");
        let user = dir.path().join("run.partial");
        std::fs::write(&user, "mine").expect("seed");
        write(&dir.path().join("run.ckpt"), b"checkpoint").expect("writes");
        assert_eq!(std::fs::read_to_string(&user).expect("read"), "mine");
    }

    #[test]
    fn non_regular_targets_are_refused_by_name() {
        let dir = tempfile::tempdir().expect("dir");
        for path in [dir.path().to_path_buf(), PathBuf::from("/dev/null")] {
            let e = write(&path, b"x").expect_err("refused");
            assert!(e.to_string().contains(&path.display().to_string()), "{e}");
            assert!(check_target(&path).is_err());
        }
        let missing = dir.path().join("no-such-dir").join("f");
        assert!(check_target(&missing).is_err());
    }

    #[test]
    fn a_symbolic_link_is_followed() {
        let dir = tempfile::tempdir().expect("dir");
        let real = dir.path().join("real.json");
        let link = dir.path().join("link.json");
        std::fs::write(&real, "old").expect("seed");
        std::os::unix::fs::symlink(&real, &link).expect("link");
        write(&link, b"new").expect("writes");
        assert_eq!(std::fs::read_to_string(&real).expect("read"), "new");
        assert!(std::fs::symlink_metadata(&link).expect("link").is_symlink());
    }

    #[test]
    fn two_names_of_one_file_clash() {
        let dir = tempfile::tempdir().expect("dir");
        let a = dir.path().join("x");
        let b = dir.path().join(".").join("x");
        let e = check_outputs(&[("--out", &a), ("--checkpoint", &b)]).expect_err("same file");
        assert!(e.to_string().contains("--checkpoint"), "{e}");
        assert!(e.to_string().contains("--out"), "{e}");
        check_outputs(&[("--out", &a), ("--checkpoint", &dir.path().join("y"))]).expect("distinct");
    }
}

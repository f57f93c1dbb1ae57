//! geotask-atomic: the one atomic file writer of the workspace.
//!
//! A file is written to a temporary file in the target's own folder (so the final rename
//! never crosses a file system), flushed to disk (`fsync`), then renamed over the target.
//! A reader therefore sees either the old file or the complete new one, never a partial
//! write; an interrupted or failed write leaves the old file untouched and removes its
//! temporary file (`tempfile` deletes it on drop).
//!
//! Errors are plain [`std::io::Error`]s: each crate wraps them in its own typed error, naming
//! the file (`Io { path, source }`).
//!
//! ```
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("weights.bin");
//! geotask_atomic::write(&path, b"first")?;
//! geotask_atomic::write(&path, b"second")?;
//! assert_eq!(std::fs::read(&path)?, b"second");
//! # Ok::<(), std::io::Error>(())
//! ```

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// The folder a temporary file for `path` goes in: `path`'s parent, or `.` for a bare name.
fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A temporary file for `path` in its folder, with `prefix` and `suffix` in its name and the
/// permissions a plain `File::create` would give (`0o666` less the process's umask, on Unix):
/// without them tempfile's private `0o600` would reach the target through the rename, and a
/// lab's shared runs, videos and logs would be unreadable to everyone but their writer.
fn temp_for(path: &Path, prefix: &str, suffix: &str) -> io::Result<tempfile::NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(prefix).suffix(suffix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(folder_of(path))
}

/// Refuses a path without a file name (`/`, `..`, an empty path).
fn check_name(path: &Path) -> io::Result<()> {
    if path.file_name().is_none() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{} has no file name", path.display()),
        ));
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically (temporary file, fsync, rename).
///
/// # Errors
/// The OS error of creating, writing, syncing or renaming; `InvalidInput` for a path
/// without a file name. The target is unchanged on error.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically through a writer: `fill` writes the whole content into the
/// temporary file, which is then synced and renamed over `path`.
///
/// # Errors
/// `fill`'s error, or the OS error of creating, syncing or renaming; the target is
/// unchanged on error.
pub fn write_with<F>(path: &Path, fill: F) -> io::Result<()>
where
    F: FnOnce(&mut dyn Write) -> io::Result<()>,
{
    check_name(path)?;
    let mut tmp = temp_for(path, ".tmp", "")?;
    {
        let mut buffered = io::BufWriter::new(tmp.as_file_mut());
        fill(&mut buffered)?;
        buffered.flush()?;
    }
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// Writes `path` atomically through a library that writes to a path itself (an image
/// encoder, a plotting backend, a weights recorder): `fill` gets the path of a temporary
/// file in the target's folder carrying the target's extension, which is then synced and
/// renamed over `path`. A library error goes through `io::Error::other`.
///
/// # Errors
/// `fill`'s error, or the OS error of creating, syncing or renaming; the target is
/// unchanged on error and the temporary file removed.
pub fn write_via_path<F>(path: &Path, fill: F) -> io::Result<()>
where
    F: FnOnce(&Path) -> io::Result<()>,
{
    check_name(path)?;
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = temp_for(path, ".tmp-", &ext)?;
    fill(tmp.path())?;
    // The library wrote through its own handle: reopen to sync what reached the file.
    std::fs::File::open(tmp.path())?.sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// A file being written atomically by a streaming writer (an MCAP writer that seeks back to
/// patch its records): bytes go to a temporary file in the target's folder; [`commit`]
/// syncs it and renames it over the target. Dropped without `commit`, it removes the
/// temporary file and leaves the target as it was. A process killed while writing (no drop)
/// leaves the temporary file, `.<name>.<random>.partial` beside the target.
///
/// [`commit`]: AtomicFile::commit
#[derive(Debug)]
pub struct AtomicFile {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl AtomicFile {
    /// Starts writing `path`.
    ///
    /// # Errors
    /// The OS error of creating the temporary file; `InvalidInput` for a path without a
    /// file name.
    pub fn create(path: &Path) -> io::Result<Self> {
        check_name(path)?;
        // Named after its target, so a process killed while streaming leaves a file a
        // person can find (`.run.mcap.XXXXXX.partial` beside `run.mcap`): readers that
        // salvage a truncated stream read it up to its last complete record.
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Self {
            tmp: temp_for(path, &format!(".{name}."), ".partial")?,
            path: path.to_path_buf(),
        })
    }

    /// The temporary file's path (for error messages while writing).
    pub fn temp_path(&self) -> &Path {
        self.tmp.path()
    }

    /// Syncs the content to disk and renames it over the target; returns its size in bytes.
    ///
    /// # Errors
    /// The OS error of syncing, reading the size or renaming; the temporary file is removed
    /// and the target unchanged on error.
    pub fn commit(self) -> io::Result<u64> {
        self.tmp.as_file().sync_all()?;
        let bytes = self.tmp.as_file().metadata()?.len();
        self.tmp.persist(&self.path).map_err(|e| e.error)?;
        Ok(bytes)
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.tmp.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.tmp.flush()
    }
}

impl io::Seek for AtomicFile {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.tmp.seek(pos)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn replaces_whole_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        write(&path, b"old").unwrap();
        write(&path, b"new content").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new content");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "only the target remains");
    }

    #[cfg(unix)]
    #[test]
    fn every_writer_gives_the_permissions_of_a_plain_create() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let plain = dir.path().join("plain");
        std::fs::File::create(&plain).unwrap();
        let (a, b, c) = (
            dir.path().join("a"),
            dir.path().join("b.png"),
            dir.path().join("c"),
        );
        write(&a, b"x").unwrap();
        write_via_path(&b, |tmp| std::fs::write(tmp, b"y")).unwrap();
        let mut f = AtomicFile::create(&c).unwrap();
        f.write_all(b"z").unwrap();
        f.commit().unwrap();
        for p in [&a, &b, &c] {
            assert_eq!(mode(p), mode(&plain), "{}", p.display());
        }
        assert_ne!(
            mode(&a),
            0o600,
            "not tempfile's private mode (umask 077 aside)"
        );
    }

    #[test]
    fn a_failed_fill_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.bin");
        write(&path, b"old").unwrap();
        let err = write_with(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("encoder failed"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "encoder failed");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn via_path_keeps_the_extension_and_cleans_up_on_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.png");
        write_via_path(&path, |tmp| {
            assert_eq!(tmp.extension().unwrap(), "png");
            assert_eq!(tmp.parent().unwrap(), dir.path());
            std::fs::write(tmp, b"png bytes")
        })
        .unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"png bytes");
        let r = write_via_path(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(io::Error::other("boom"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"png bytes");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_streamed_file_appears_only_on_commit() {
        use std::io::{Seek, SeekFrom};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("demo.mcap");
        std::fs::write(&path, b"old").unwrap();
        let mut f = AtomicFile::create(&path).unwrap();
        f.write_all(b"xxxxtail").unwrap();
        f.seek(SeekFrom::Start(0)).unwrap();
        f.write_all(b"head").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(f.commit().unwrap(), 8);
        assert_eq!(std::fs::read(&path).unwrap(), b"headtail");
        let dropped = AtomicFile::create(&path).unwrap();
        drop(dropped);
        assert_eq!(std::fs::read(&path).unwrap(), b"headtail");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_path_without_a_name_or_folder_is_an_error() {
        assert_eq!(
            write(Path::new("/"), b"x").unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("no/such/folder/f.txt");
        assert!(write(&missing, b"x").is_err());
    }
}

//! Atomic file replacement: write a temporary file beside the target, then
//! rename it over the target, so readers (ParaView, a plotting script, a
//! resumed run) never see a half-written file.
//!
//! The temporary file is `<path>.tmp-<pid>` in the same directory as `path`,
//! so the final rename never crosses a file-system boundary. Data is flushed
//! to the operating system but not `fsync`ed: the goal is protection against
//! readers seeing partial files and against a crash of this process, not
//! against power loss.

use std::ffi::OsString;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Capacity of the buffer used by [`write_atomic_with`] (1 MiB).
const BUFFER_CAPACITY: usize = 1 << 20;

/// Write `bytes` to `path` atomically: write `path` + ".tmp-<pid>" in the same
/// directory, fsync-free flush, then rename over `path`.
///
/// On error the temporary file is removed and any existing file at `path` is
/// left untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Same, but the content is produced by a closure writing into a BufWriter
/// (for large files).
///
/// The closure receives a writer backed by a 1 MiB [`BufWriter`] over the
/// temporary file. If the closure returns an error (or panics), or flushing
/// or renaming fails, the temporary file is removed and any existing file at
/// `path` is left untouched.
pub fn write_atomic_with<F: FnOnce(&mut dyn Write) -> io::Result<()>>(
    path: &Path,
    f: F,
) -> io::Result<()> {
    let tmp = temp_path(path)?;
    let file = File::create(&tmp)?;
    // From here on the guard removes the temporary file unless disarmed.
    let guard = TempGuard { path: Some(tmp) };
    let mut writer = BufWriter::with_capacity(BUFFER_CAPACITY, file);
    f(&mut writer)?;
    writer.flush()?;
    // Close the file before renaming (required on some platforms).
    let file = writer.into_inner().map_err(|e| e.into_error())?;
    drop(file);
    let tmp = guard.path.as_deref().expect("guard is armed");
    fs::rename(tmp, path)?;
    guard.disarm();
    Ok(())
}

/// The temporary path used for `path`: same directory, file name plus
/// `.tmp-<pid>`.
fn temp_path(path: &Path) -> io::Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("cannot write {}: path has no file name", path.display()),
        )
    })?;
    let mut tmp_name = OsString::from(name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    Ok(path.with_file_name(tmp_name))
}

/// Removes the temporary file on drop unless [`TempGuard::disarm`] was called.
struct TempGuard {
    path: Option<PathBuf>,
}

impl TempGuard {
    /// Keep the file (it has been renamed into place).
    fn disarm(mut self) {
        self.path = None;
    }
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            // Best effort: the original error is more useful than this one.
            let _ = fs::remove_file(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Names of all entries in `dir`, sorted.
    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_new_file_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        write_atomic(&p, b"hello").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"hello");
        assert_eq!(entries(dir.path()), vec!["out.txt".to_string()]);
    }

    #[test]
    fn replaces_existing_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.txt");
        fs::write(&p, b"old content that is longer").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"new");
        assert_eq!(entries(dir.path()), vec!["out.txt".to_string()]);
    }

    #[test]
    fn temp_name_is_beside_target_with_pid() {
        let p = Path::new("/some/dir/frame.vtu");
        let t = temp_path(p).unwrap();
        assert_eq!(t.parent(), p.parent());
        assert_eq!(
            t.file_name().unwrap().to_string_lossy(),
            format!("frame.vtu.tmp-{}", std::process::id())
        );
    }

    #[test]
    fn with_closure_writes_large_content() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.bin");
        let chunk = vec![7u8; 100_000];
        write_atomic_with(&p, |w| {
            for _ in 0..30 {
                w.write_all(&chunk)?;
            }
            w.write_all(b"end")
        })
        .unwrap();
        let got = fs::read(&p).unwrap();
        assert_eq!(got.len(), 3_000_003);
        assert!(got[..3_000_000].iter().all(|&b| b == 7));
        assert_eq!(&got[3_000_000..], b"end");
        assert_eq!(entries(dir.path()), vec!["big.bin".to_string()]);
    }

    #[test]
    fn closure_error_removes_temp_and_keeps_original() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("keep.txt");
        fs::write(&p, b"original").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("boom"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "boom");
        assert_eq!(fs::read(&p).unwrap(), b"original");
        assert_eq!(entries(dir.path()), vec!["keep.txt".to_string()]);
    }

    #[test]
    fn closure_panic_removes_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("panic.txt");
        let result = std::panic::catch_unwind(|| {
            let _ = write_atomic_with(&p, |w| {
                w.write_all(b"partial")?;
                panic!("writer panicked");
            });
        });
        assert!(result.is_err());
        assert!(entries(dir.path()).is_empty());
    }

    #[test]
    fn rename_failure_removes_temp() {
        // Renaming a file over a non-empty directory fails.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("occupied");
        fs::create_dir(&p).unwrap();
        fs::write(p.join("inner"), b"x").unwrap();
        assert!(write_atomic(&p, b"data").is_err());
        assert_eq!(entries(dir.path()), vec!["occupied".to_string()]);
        assert_eq!(fs::read(p.join("inner")).unwrap(), b"x");
    }

    #[test]
    fn missing_directory_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("no_such_dir").join("f.txt");
        let err = write_atomic(&p, b"x").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::NotFound);
    }

    #[test]
    fn path_without_file_name_is_an_error() {
        let err = write_atomic(Path::new("/"), b"x").unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }
}

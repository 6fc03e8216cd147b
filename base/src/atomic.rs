//! File writing that never leaves a half-written file under the final name.

use std::fs::File;
use std::io::{BufWriter, Result, Write};
use std::path::{Path, PathBuf};

/// What a temporary file's name carries before the writer's process id.
const TEMP_MARK: &str = ".tmp-";

/// The temporary sibling of `path` that a write goes to before the rename.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!("{TEMP_MARK}{}", std::process::id()));
    path.with_file_name(name)
}

/// Removes the temporary files in `dir` ([`temp_path`]) that writers killed before their
/// rename left behind, those whose process is gone, and returns how many. Where `/proc` does
/// not say which processes run (not Linux), nothing is removed. A missing `dir` has none.
pub fn remove_stale_temps(dir: &Path) -> Result<usize> {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() || !dir.is_dir() {
        return Ok(0);
    }
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some(pid) = name.rsplit_once(TEMP_MARK).and_then(|(_, pid)| pid.parse::<u32>().ok()) else { continue };
        if pid != std::process::id() && !proc.join(pid.to_string()).exists() && path.is_file() {
            std::fs::remove_file(&path)?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Writes `path` atomically: `fill` writes a temporary sibling, which is synced and then renamed
/// over `path`; on any error the temporary file is removed. Parent directories are created.
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut BufWriter<File>) -> Result<()>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = BufWriter::new(File::create(&tmp)?);
        fill(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_temporary_files_are_removed_and_live_ones_kept() {
        let dir = std::env::temp_dir().join(format!("waymark-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A process id above Linux's maximum (2^22) never runs.
        let stale = dir.join("cell.json.tmp-4999999");
        let live = temp_path(&dir.join("cell.json"));
        let other = dir.join("notes.tmp-x");
        for p in [&stale, &live, &other] {
            std::fs::write(p, b"partial").unwrap();
        }
        write_atomic(&dir.join("done.json"), b"{}").unwrap();
        let removed = remove_stale_temps(&dir).unwrap();
        if Path::new("/proc/self").exists() {
            assert_eq!(removed, 1);
            assert!(!stale.exists());
        }
        assert!(live.exists() && other.exists() && dir.join("done.json").exists());
        assert_eq!(remove_stale_temps(&dir.join("missing")).unwrap(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! File writing that never leaves a half-written file under the final name.

use std::fs::File;
use std::io::{BufWriter, Result, Write};
use std::path::{Path, PathBuf};

/// What a temporary file's name carries before its writer's tag (`<host>-<pid>-<n>`).
const TEMP_MARK: &str = ".tmp-";

/// Another host's temporary file is taken for abandoned once untouched this long: its process
/// cannot be looked up from here, and no write of waymark's lasts a day.
const OTHER_HOST_STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(24 * 3600);

/// This host's name as temporary names carry it (letters, digits, `.`; anything else `_`):
/// processes on two hosts of a shared file system, such as the nodes of a cluster, can have the
/// same process id.
fn host() -> &'static str {
    static HOST: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    HOST.get_or_init(|| {
        let mut buf = [0u8; 256];
        // SAFETY: gethostname writes at most `buf.len()` bytes into `buf`.
        let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
        let name =
            if ok { String::from_utf8_lossy(&buf[..buf.iter().position(|&b| b == 0).unwrap_or(buf.len())]).into_owned() } else { String::new() };
        let name: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '.' { c } else { '_' }).collect();
        if name.is_empty() { "host".to_string() } else { name }
    })
}

/// The temporary sibling of `path` that a write goes to before the rename:
/// `<name>.tmp-<host>-<pid>-<n>`, `n` counting this process's writes, so two threads, two
/// processes or two hosts writing the same file never share a temporary file.
pub fn temp_path(path: &Path) -> PathBuf {
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!("{TEMP_MARK}{}-{}-{n}", host(), std::process::id()));
    path.with_file_name(name)
}

/// Whether the temporary file `path`, named `tag` after [`TEMP_MARK`], was left by a writer that
/// is gone: on this host, one whose process no longer runs; from another host, one untouched for
/// [`OTHER_HOST_STALE_AFTER`].
fn is_abandoned(path: &Path, tag: &str, proc: &Path) -> bool {
    let mut parts = tag.rsplitn(3, '-');
    let (Some(n), Some(pid), Some(writer_host)) = (parts.next(), parts.next(), parts.next()) else { return false };
    let (Ok(_), Ok(pid)) = (n.parse::<u64>(), pid.parse::<u32>()) else { return false };
    if writer_host == host() {
        return pid != std::process::id() && !proc.join(pid.to_string()).exists();
    }
    let age = std::fs::metadata(path).and_then(|m| m.modified()).ok().and_then(|t| t.elapsed().ok());
    age.is_some_and(|a| a > OTHER_HOST_STALE_AFTER)
}

/// Removes the temporary files in `dir` ([`temp_path`]) that writers killed before their
/// rename left behind ([`is_abandoned`]), and returns how many. Where `/proc` does not say which
/// processes run (not Linux), nothing is removed. A missing `dir` has none.
pub fn remove_stale_temps(dir: &Path) -> Result<usize> {
    let proc = Path::new("/proc");
    if !proc.join("self").exists() || !dir.is_dir() {
        return Ok(0);
    }
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some((_, tag)) = name.rsplit_once(TEMP_MARK) else { continue };
        if path.is_file() && is_abandoned(&path, tag, proc) {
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
        let stale = dir.join(format!("cell.json.tmp-{}-4999999-0", host()));
        let live = temp_path(&dir.join("cell.json"));
        let other = dir.join("notes.tmp-x");
        // Another node's: kept while recent (its process cannot be looked up), removed after a day.
        let other_host_recent = dir.join("a.json.tmp-node-7.cluster-4999999-3");
        let other_host_old = dir.join("b.json.tmp-node-7.cluster-4999999-4");
        for p in [&stale, &live, &other, &other_host_recent, &other_host_old] {
            std::fs::write(p, b"partial").unwrap();
        }
        let two_days_ago = std::time::SystemTime::now() - 2 * OTHER_HOST_STALE_AFTER;
        File::options().write(true).open(&other_host_old).unwrap().set_modified(two_days_ago).unwrap();
        write_atomic(&dir.join("done.json"), b"{}").unwrap();
        let removed = remove_stale_temps(&dir).unwrap();
        if Path::new("/proc/self").exists() {
            assert_eq!(removed, 2);
            assert!(!stale.exists() && !other_host_old.exists());
        }
        assert!(live.exists() && other.exists() && other_host_recent.exists() && dir.join("done.json").exists());
        assert_eq!(remove_stale_temps(&dir.join("missing")).unwrap(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_names_differ_between_writes() {
        let path = Path::new("/data/cell.json");
        let (a, b) = (temp_path(path), temp_path(path));
        assert_ne!(a, b);
        let name = a.file_name().unwrap().to_str().unwrap();
        assert!(name.starts_with(&format!("cell.json.tmp-{}-{}-", host(), std::process::id())), "{name}");
    }
}

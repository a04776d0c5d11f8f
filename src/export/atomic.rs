//! Crash-safe file and folder writes: write to a temporary name in the same folder, then rename,
//! so a killed run never leaves a half-written file behind.
//!
//! Temporary names end in the writing process's tag `HOST-NS-PID-START` (its host name, PID
//! namespace, process id and start time in clock ticks since boot), so that a later run can
//! tell the leftovers of a killed run from those of one still running: [`remove_stale_leftovers`]
//! touches only entries of its own user whose process is provably gone (same host and PID
//! namespace, and no process with that id and start time). On another host or in another
//! container, or without `/proc`, nothing can be proved and nothing is touched. A set-aside old
//! results folder whose replacement never arrived is moved back, not deleted.

use std::collections::HashSet;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Writes `bytes` to `path` atomically (temporary sibling + fsync + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", process_tag()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

/// Serialises `value` as JSON and writes it atomically.
pub fn write_json_atomic<T: serde::Serialize>(
    path: &Path,
    value: &T,
    pretty: bool,
) -> std::io::Result<()> {
    let bytes = if pretty {
        serde_json::to_vec_pretty(value)
    } else {
        serde_json::to_vec(value)
    }
    .map_err(std::io::Error::other)?;
    write_atomic(path, &bytes)
}

/// A results folder being written: everything goes into a hidden staging folder that replaces
/// the final folder only when [`StagedDir::commit`] is called. Dropping it uncommitted removes the
/// staging folder, so a failed job leaves nothing under its name.
pub struct StagedDir {
    staging: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl StagedDir {
    pub fn new(target: &Path) -> std::io::Result<Self> {
        let parent = target.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent)?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "job".into());
        clear_leftovers_once(parent);
        let staging = parent.join(format!(".{name}.partial-{}", process_tag()));
        if staging.exists() {
            std::fs::remove_dir_all(&staging)?;
        }
        std::fs::create_dir_all(&staging)?;
        Ok(StagedDir {
            staging,
            target: target.to_path_buf(),
            committed: false,
        })
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Replaces the target folder by the staged one. The old folder is moved aside first and
    /// deleted afterwards, so at every instant either the old or the new complete set exists.
    pub fn commit(mut self) -> std::io::Result<PathBuf> {
        let parent = self.target.parent().unwrap_or(Path::new("."));
        let name = self
            .target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let old = parent.join(format!(".{name}.old-{}", process_tag()));
        let had_old = self.target.exists();
        if had_old {
            if old.exists() {
                std::fs::remove_dir_all(&old)?;
            }
            std::fs::rename(&self.target, &old)?;
        }
        if let Err(e) = std::fs::rename(&self.staging, &self.target) {
            if had_old {
                let _ = std::fs::rename(&old, &self.target);
            }
            return Err(e);
        }
        self.committed = true;
        if had_old {
            std::fs::remove_dir_all(&old)?;
        }
        Ok(self.target.clone())
    }
}

/// The kinds of temporary names this module gives (`.NAME.KIND-TAG`).
const LEFTOVER_KINDS: [&str; 3] = [".partial-", ".old-", ".tmp-"];

/// This process's tag `HOST-NS-PID-START` (see the module documentation).
pub fn process_tag() -> String {
    static TAG: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TAG.get_or_init(|| {
        let pid = std::process::id();
        format!(
            "{}-{}-{pid}-{}",
            host_name(),
            pid_namespace(),
            process_start_ticks(pid).unwrap_or(0)
        )
    })
    .clone()
}

/// The inode of this process's PID namespace (`/proc/self/ns/pid` reads `pid:[N]`), 0 when
/// unknown: process ids are only comparable within one namespace.
fn pid_namespace() -> u64 {
    std::fs::read_link("/proc/self/ns/pid")
        .ok()
        .and_then(|l| {
            let l = l.to_string_lossy().into_owned();
            l.trim_start_matches("pid:[")
                .trim_end_matches(']')
                .parse()
                .ok()
        })
        .unwrap_or(0)
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .ok()
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into())
}

/// Field 22 of `/proc/PID/stat`, the process's start time; `None` when there is no such
/// process (or no `/proc`).
fn process_start_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let after_name = &stat[stat.rfind(')')? + 1..];
    after_name.split_whitespace().nth(19)?.parse().ok()
}

/// Whether a temporary name's tag belongs to a process that has provably ended.
fn tag_is_dead(tag: &str) -> bool {
    let mut parts = tag.rsplitn(4, '-');
    let (Some(start), Some(pid), Some(ns), Some(host)) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return false;
    };
    let (Ok(start), Ok(pid), Ok(ns)) =
        (start.parse::<u64>(), pid.parse::<u32>(), ns.parse::<u64>())
    else {
        return false;
    };
    // Without /proc for this very process, or from another host or PID namespace, nothing can
    // be proved.
    let here = pid_namespace();
    if process_start_ticks(std::process::id()).is_none()
        || host != host_name()
        || here == 0
        || ns != here
    {
        return false;
    }
    process_start_ticks(pid) != Some(start)
}

/// Whether `meta` belongs to this process's user (another user's processes may be hidden from
/// `/proc`, so their absence proves nothing).
#[cfg(unix)]
fn owned_by_me(meta: &std::fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|me| me.uid() == meta.uid())
}

#[cfg(not(unix))]
fn owned_by_me(_: &std::fs::Metadata) -> bool {
    false
}

/// Clears `dir` of what killed runs left behind (see the module documentation): their staging
/// folders and temporary files are removed, and a set-aside old results folder whose
/// replacement never arrived is moved back under its name. Best effort: what cannot be read,
/// removed or moved stays. Returns how many entries were cleared.
pub fn remove_stale_leftovers(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut cleared = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !name.starts_with('.') {
            continue;
        }
        let Some((kind, at)) = LEFTOVER_KINDS
            .iter()
            .find_map(|kind| name.rfind(kind).map(|at| (*kind, at)))
        else {
            continue;
        };
        let tag = &name[at + kind.len()..];
        let path = entry.path();
        let mine = std::fs::symlink_metadata(&path).is_ok_and(|m| owned_by_me(&m));
        if !mine || !tag_is_dead(tag) {
            continue;
        }
        // `.NAME.old-TAG` with no NAME: the killed run had moved the old results aside and not
        // yet moved the new ones in; the old ones are the only copy.
        let original = dir.join(&name[1..at]);
        let done = if kind == ".old-" && !original.exists() {
            std::fs::rename(&path, &original)
        } else if path.is_dir() {
            std::fs::remove_dir_all(&path)
        } else {
            std::fs::remove_file(&path)
        };
        if done.is_ok() {
            tracing::info!(path = %path.display(), "cleared the leftover of a killed run");
            cleared += 1;
        }
    }
    cleared
}

/// [`remove_stale_leftovers`] once per folder and process: a sweep stages its variants side by
/// side, and one scan of their folder suffices.
fn clear_leftovers_once(dir: &Path) {
    static CLEARED: Mutex<Option<HashSet<PathBuf>>> = Mutex::new(None);
    let mut cleared = CLEARED.lock().unwrap_or_else(|e| e.into_inner());
    if cleared
        .get_or_insert_with(HashSet::new)
        .insert(dir.to_path_buf())
    {
        remove_stale_leftovers(dir);
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_stage_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("job");
        {
            let st = StagedDir::new(&target).unwrap();
            write_atomic(&st.path().join("a.txt"), b"x").unwrap();
        }
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn leftovers_of_dead_processes_are_cleared_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let (host, ns) = (host_name(), pid_namespace());
        // A process id above the kernel's limit (2^22) never exists.
        let dead = format!("{host}-{ns}-4194999-12345");
        let mine = process_tag();
        for name in [
            format!(".job.partial-{dead}"),
            format!(".job.old-{dead}"),
            format!(".gone.old-{dead}"),
            format!(".job.partial-{mine}"),
            format!(".job.partial-otherhost-{ns}-4194999-1"),
            format!(".job.partial-{host}-1-4194999-1"),
            ".job.partial-4194999".to_string(),
            "job".to_string(),
        ] {
            std::fs::create_dir_all(dir.path().join(name)).unwrap();
        }
        std::fs::write(
            dir.path().join(format!(".job.status.json.tmp-{dead}")),
            b"{",
        )
        .unwrap();
        std::fs::write(dir.path().join("visible.partial-x-1-4194999-1"), b"").unwrap();
        assert_eq!(remove_stale_leftovers(dir.path()), 4);
        let mut left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        // This (living) process's folder, another host's and another PID namespace's, an
        // untagged old-style one and a name that is not hidden all stay; the old results of
        // `gone`, whose new ones never arrived, are back under their name.
        let mut expected = vec![
            format!(".job.partial-{mine}"),
            format!(".job.partial-{host}-1-4194999-1"),
            ".job.partial-4194999".to_string(),
            format!(".job.partial-otherhost-{ns}-4194999-1"),
            "gone".to_string(),
            "job".to_string(),
            "visible.partial-x-1-4194999-1".to_string(),
        ];
        expected.sort();
        assert_eq!(left, expected);
    }

    #[test]
    fn commit_replaces_old_results() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("job");
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("stale.txt"), b"old").unwrap();
        let st = StagedDir::new(&target).unwrap();
        write_atomic(&st.path().join("new.txt"), b"new").unwrap();
        st.commit().unwrap();
        assert!(target.join("new.txt").exists());
        assert!(!target.join("stale.txt").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}

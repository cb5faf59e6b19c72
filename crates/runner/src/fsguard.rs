//! Refuse databases on network filesystems, where SQLite's POSIX locks (and WAL's shared
//! memory) are unreliable and concurrent writers can corrupt the file.

use std::path::{Path, PathBuf};

/// Filesystem types on which we refuse to open a database.
pub const NETWORK_FS: &[&str] = &[
    "nfs", "nfs4", "cifs", "smb3", "smbfs", "fuse.sshfs", "sshfs", "9p", "afs", "ceph", "glusterfs",
    "fuse.glusterfs", "lustre", "gpfs", "fuse.s3fs", "davfs", "fuse.rclone", "beegfs", "ocfs2", "gfs2",
];

/// Unescape `/proc/mounts` octal escapes (`\040` = space).
fn unescape(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'\\'
            && i + 4 <= b.len()
            && let Ok(v) = u8::from_str_radix(std::str::from_utf8(&b[i + 1..i + 4]).unwrap_or(""), 8)
        {
            out.push(v);
            i += 4;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The filesystem type of the mount holding `dir`, from a `/proc/mounts` text (longest
/// matching mount point wins).
pub fn fs_type_of(mounts: &str, dir: &Path) -> Option<String> {
    let mut best: Option<(usize, String)> = None;
    for line in mounts.lines() {
        let mut f = line.split_whitespace();
        let (_dev, mp, ty) = match (f.next(), f.next(), f.next()) {
            (Some(a), Some(b), Some(c)) => (a, unescape(b), c),
            _ => continue,
        };
        let mpp = Path::new(&mp);
        if dir.starts_with(mpp) {
            let len = mp.len();
            if best.as_ref().is_none_or(|(l, _)| len >= *l) {
                best = Some((len, ty.to_string()));
            }
        }
    }
    best.map(|(_, t)| t)
}

/// Error if the directory that will hold `db` is on a network filesystem.
pub fn check_local(db: &Path) -> Result<(), String> {
    let dir: PathBuf = db
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
    let Ok(mounts) = std::fs::read_to_string("/proc/mounts") else { return Ok(()) };
    match fs_type_of(&mounts, &dir) {
        Some(t) if NETWORK_FS.contains(&t.as_str()) => Err(format!(
            "refusing to use database {}: its directory {} is on a `{t}` network filesystem, where \
             SQLite locking is unsafe; put the database on a local disk",
            db.display(),
            dir.display()
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_nfs_by_longest_prefix() {
        let m = "/dev/sda1 / ext4 rw 0 0\nserver:/x /data nfs4 rw 0 0\n/dev/sdb /data/local xfs rw 0 0\n";
        assert_eq!(fs_type_of(m, Path::new("/data/runs")).as_deref(), Some("nfs4"));
        assert_eq!(fs_type_of(m, Path::new("/data/local/a")).as_deref(), Some("xfs"));
        assert_eq!(fs_type_of(m, Path::new("/home")).as_deref(), Some("ext4"));
        assert_eq!(fs_type_of(m, Path::new("/database")).as_deref(), Some("ext4"));
    }
}

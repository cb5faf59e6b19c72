//! Whole-file writes that a crash can never leave half done: write `<name>.tmp`, fsync it,
//! rename it over the final name, fsync the directory. A reader sees the old file or the new
//! one; a torn `.tmp` is never read (readers only open final names). Used for checkpoints,
//! result segments, job specs and samples in a run directory, also over NFS (rename within a
//! directory is atomic there too).

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::Path;

/// Write `bytes` to `path` atomically (creating the parent directory).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    fs::rename(&tmp, path)?;
    File::open(dir)?.sync_all()
}

/// A checksummed file image: `magic` (8 bytes) · version u32 · payload length u64 · payload ·
/// CRC32 of everything before it (little-endian).
pub fn frame(magic: &[u8; 8], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::with_capacity(payload.len() + 24);
    b.extend_from_slice(magic);
    b.extend_from_slice(&version.to_le_bytes());
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    b.extend_from_slice(payload);
    let crc = crc32fast::hash(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    b
}

/// Verify a [`frame`]d image; returns (payload, crc).
pub fn unframe<'a>(magic: &[u8; 8], version: u32, b: &'a [u8]) -> Result<(&'a [u8], u32), String> {
    if b.len() < 24 {
        return Err("truncated".into());
    }
    if &b[..8] != magic {
        return Err("not a file of this kind (bad magic)".into());
    }
    let (body, crc) = b.split_at(b.len() - 4);
    let crc = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    if crc32fast::hash(body) != crc {
        return Err("checksum mismatch (corrupt or truncated)".into());
    }
    let ver = u32::from_le_bytes([body[8], body[9], body[10], body[11]]);
    if ver != version {
        return Err(format!("unsupported version {ver} (this build reads {version})"));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&body[12..20]);
    let payload = &body[20..];
    if payload.len() as u64 != u64::from_le_bytes(len) {
        return Err("payload length does not match its header".into());
    }
    Ok((payload, crc))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_round_trip_and_damage() {
        let img = frame(b"TESTFILE", 3, b"hello");
        assert_eq!(unframe(b"TESTFILE", 3, &img).unwrap().0, b"hello");
        assert!(unframe(b"TESTFILE", 4, &img).is_err());
        assert!(unframe(b"OTHERONE", 3, &img).is_err());
        assert!(unframe(b"TESTFILE", 3, &img[..img.len() - 1]).is_err());
        for k in 0..img.len() {
            let mut d = img.clone();
            d[k] ^= 0x04;
            assert!(unframe(b"TESTFILE", 3, &d).is_err(), "flip at byte {k} not caught");
        }
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_tmp() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("sub/x.bin");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = fs::read_dir(p.parent().unwrap()).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from("x.bin")]);
    }
}

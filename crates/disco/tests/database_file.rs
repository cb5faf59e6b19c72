//! The database file as users handle it (issue 10, items 10, 11, 15 and 16): wrong `--db`
//! paths, read-only folders, databases of older and newer schemas, network filesystems,
//! copying a finished database, backups.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;

/// A job of a few tenths of a second.
fn tiny(dir: &Path) -> std::path::PathBuf {
    campaign(dir, "tiny", 30, 0.01, "0.5", "")
}

#[test]
fn bad_database_paths_give_one_clear_error_naming_the_path_and_create_nothing() {
    let d = tempfile::tempdir().unwrap();
    let c = tiny(d.path());
    let folder = d.path().join("results");
    std::fs::create_dir(&folder).unwrap();
    let text = d.path().join("notes.txt");
    std::fs::write(&text, "not a database\n").unwrap();
    // Another program's SQLite database.
    let other = d.path().join("other.sqlite");
    sql(&other, &["CREATE TABLE t (x)", "PRAGMA journal_mode = DELETE"]);
    let before = tree(d.path());
    let null_side = Path::new("/dev/null.d");
    let null_side_existed = null_side.exists();
    for (db, what) in [
        (folder.as_path(), "is a directory"),
        (text.as_path(), "is not an SQLite database"),
        (Path::new("/dev/null"), "is not a regular file"),
        (other.as_path(), "not a disco one"),
    ] {
        for args in [
            vec!["run", s(&c), "--db", s(db)],
            vec!["submit", s(&c), "--db", s(db)],
            vec!["status", "--db", s(db)],
            vec!["cancel", "--db", s(db), "x"],
        ] {
            let out = disco(&args);
            assert!(!out.status.success(), "{args:?}");
            let err = stderr(&out);
            assert_eq!(err.lines().count(), 1, "one line: {err}");
            assert!(err.contains(s(db)) && err.contains(what), "{args:?}: {err}");
            assert!(!err.contains("code:"), "no bare SQLite codes: {err}");
        }
    }
    assert_eq!(tree(d.path()), before, "no stray NAME.d folders or files");
    if !null_side_existed {
        let made = null_side.exists();
        let _ = std::fs::remove_dir_all(null_side);
        assert!(!made, "/dev/null.d was created");
    }
    // `cancel` on a database that does not exist does not create it.
    let missing = d.path().join("missing.sqlite");
    let out = disco(&["cancel", "--db", s(&missing), "abc"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("does not exist"), "{}", stderr(&out));
    assert_eq!(tree(d.path()), before);
    // Pool settings that make no sense are refused before anything is touched.
    let db = d.path().join("x.sqlite");
    for bad in [["--checkpoint-secs", "0"], ["--checkpoint-secs", "nan"], ["--checkpoint-secs", "inf"], ["--workers", "0"]] {
        let out = disco(&["run", s(&c), "--db", s(&db), bad[0], bad[1]]);
        assert!(!out.status.success(), "{bad:?} accepted");
        assert!(stderr(&out).contains(bad[0]), "{}", stderr(&out));
    }
    assert_eq!(tree(d.path()), before);
}

#[test]
fn a_finished_database_is_one_file_and_a_backup_is_a_consistent_copy() {
    let d = tempfile::tempdir().unwrap();
    let c = tiny(d.path());
    let db = d.path().join("r.sqlite");
    ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    assert!(!Path::new(&format!("{}-wal", db.display())).exists(), "the log was folded into the file");
    let job = status(&db)[0]["job"].as_str().unwrap().to_string();
    let want = extracts(&db, &job);
    assert!(!want.is_empty());
    // The .sqlite alone, copied elsewhere (a laptop, a colleague).
    let away = tempfile::tempdir().unwrap();
    let copy = away.path().join("copy.sqlite");
    std::fs::copy(&db, &copy).unwrap();
    assert_eq!(statuses(&copy), vec!["done"]);
    assert_eq!(extracts(&copy, &job), want);
    // A backup, taken while another run holds the database open.
    let c2 = campaign(d.path(), "more", 30, 0.01, "0.25", "");
    let mut other = Proc::start(d.path(), "other", &["run", s(&c2), "--db", s(&db), "--workers", "1"]);
    let backup = away.path().join("backup.sqlite");
    ok(&["backup", "--db", s(&db), s(&backup)]);
    assert!(other.wait(std::time::Duration::from_secs(120)).success(), "{}", other.stderr());
    assert!(integrity_ok(&backup));
    assert_eq!(extracts(&backup, &job), want);
    let out = disco(&["backup", "--db", s(&db), s(&backup)]);
    assert!(!out.status.success() && stderr(&out).contains("already exists"), "{}", stderr(&out));
}

#[test]
fn read_only_commands_work_in_a_read_only_folder_and_writing_ones_say_why_they_cannot() {
    let d = tempfile::tempdir().unwrap();
    let Some(fs) = Tmpfs::mount(d.path(), "ro", "16m") else { return };
    let c = tiny(d.path());
    let db = fs.dir.join("r.sqlite");
    ok(&["run", s(&c), "--db", s(&db), "--workers", "1"]);
    let job = status(&db)[0]["job"].as_str().unwrap().to_string();
    let want = extracts(&db, &job);
    // Also a database closed cleanly but left in write-ahead-log mode (as SQLite tools and
    // older builds leave it): no -wal or -shm file beside it.
    let wal = fs.dir.join("wal.sqlite");
    std::fs::copy(&db, &wal).unwrap();
    sql(&wal, &["PRAGMA journal_mode = WAL"]);
    assert!(!Path::new(&format!("{}-wal", wal.display())).exists() && !Path::new(&format!("{}-shm", wal.display())).exists());
    fs.remount_read_only();
    let before = tree(&fs.dir);
    assert_eq!(statuses(&db), vec!["done"]);
    assert_eq!(extracts(&db, &job), want);
    assert_eq!(statuses(&wal), vec!["done"]);
    assert_eq!(extracts(&wal, &job), want);
    ok(&["query", "--db", s(&db), "friction-angles", "--format", "json"]);
    let out_dir = d.path().join("csv");
    ok(&["export", "--db", s(&db), s(&out_dir)]);
    assert!(out_dir.join("extracts.csv").exists());
    let b = d.path().join("b.sqlite");
    ok(&["backup", "--db", s(&db), s(&b)]);
    assert_eq!(extracts(&b, &job), want);
    for args in [vec!["run", s(&c), "--db", s(&db)], vec!["cancel", "--db", s(&db), &job]] {
        let out = disco(&args);
        assert!(!out.status.success());
        let err = stderr(&out);
        assert!(err.contains(s(&db)) && err.contains("read-only"), "{args:?}: {err}");
    }
    let out = disco(&["run", s(&c), "--db", s(&fs.dir.join("new.sqlite"))]);
    assert!(!out.status.success() && stderr(&out).contains("read-only"), "{}", stderr(&out));
    assert_eq!(tree(&fs.dir), before, "nothing was written");
}

/// A database with only the first `n` migrations applied, as an older disco left it, with
/// one job.
fn old_database(path: &Path, n: usize) {
    database_of(path, |i, _| i < n)
}

/// A database with the migrations `keep` (position, file name) selects applied, and one job.
fn database_of(path: &Path, keep: impl Fn(usize, &str) -> bool) {
    let migrations = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations");
    let old = tempfile::tempdir().unwrap();
    let mut files: Vec<_> = std::fs::read_dir(&migrations).unwrap().flatten().map(|e| e.path()).collect();
    files.sort();
    for (i, f) in files.iter().enumerate() {
        if keep(i, f.file_name().unwrap().to_str().unwrap()) {
            std::fs::copy(f, old.path().join(f.file_name().unwrap())).unwrap();
        }
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        use sqlx::Connection;
        let mut c = sqlx::SqliteConnection::connect(&format!("sqlite://{}?mode=rwc", path.display())).await.unwrap();
        let m = sqlx::migrate::Migrator::new(old.path()).await.unwrap();
        m.run_direct(None, &mut c, false).await.unwrap();
        sqlx::query(
            "INSERT INTO jobs (id, seq, load_path, mu, kn_r, spec, status, created_at, updated_at)
             VALUES ('0123456789ab', 1, 'shear', 0.5, 3.75e10, '{}', 'done', 0, 0)",
        )
        .execute(&mut c)
        .await
        .unwrap();
        sqlx::query("INSERT INTO extracts (job, cycle, stage, sigma_n) VALUES ('0123456789ab', 1000, 0, -2.0e6)")
            .execute(&mut c)
            .await
            .unwrap();
        sqlx::query("PRAGMA journal_mode = DELETE").execute(&mut c).await.unwrap();
        c.close().await.unwrap();
    });
}

#[test]
fn an_older_database_is_upgraded_by_a_read_only_command_or_the_versions_are_named() {
    let d = tempfile::tempdir().unwrap();
    let db = d.path().join("old.sqlite");
    old_database(&db, 2);
    // Migration 0003's column is read by `query extracts`.
    let out = ok(&["query", "--db", s(&db), "extracts", "--job", "0123456789ab", "--format", "json"]);
    assert!(stderr(&out).contains("upgraded database"), "{}", stderr(&out));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows[0]["sigma_n"], -2.0e6);
    assert!(rows[0]["mean_unbalanced_ratio"].is_null());
    assert_eq!(statuses(&db), vec!["done"]);
    // Where it cannot be written, the versions are named and nothing changes.
    let Some(fs) = Tmpfs::mount(d.path(), "ro", "4m") else { return };
    let ro = fs.dir.join("old.sqlite");
    old_database(&ro, 2);
    fs.remount_read_only();
    let out = disco(&["status", "--db", s(&ro)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    let needs = format!("needs {}", disco_runner::dbfile::known_version());
    assert!(err.contains("schema version 2") && err.contains(&needs), "{err}");
}

/// A database of the build before issue 10 (every migration but 0006, 0007 included) is
/// upgraded, although its newest version is this build's: versions are compared one by one.
#[test]
fn a_database_lacking_a_migration_older_than_its_newest_is_upgraded() {
    let d = tempfile::tempdir().unwrap();
    let db = d.path().join("main.sqlite");
    database_of(&db, |_, name| !name.starts_with("0006"));
    let out = ok(&["status", "--db", s(&db), "--format", "json"]);
    assert!(stderr(&out).contains("upgraded database"), "{}", stderr(&out));
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows[0]["status"], "done", "{rows}");
    assert_eq!(statuses(&db), vec!["done"]);
}

#[test]
fn a_database_of_a_newer_schema_is_refused_with_both_versions_and_left_as_it_is() {
    let d = tempfile::tempdir().unwrap();
    let c = tiny(d.path());
    let db = d.path().join("new.sqlite");
    ok(&["submit", s(&c), "--db", s(&db)]);
    sql(&db, &[
        "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) VALUES (99, 'from the future', 1, x'00', 0)",
        "PRAGMA journal_mode = DELETE",
    ]);
    let bytes = std::fs::read(&db).unwrap();
    let known = format!("newer than this disco knows ({})", disco_runner::dbfile::known_version());
    for args in [vec!["status", "--db", s(&db)], vec!["run", s(&c), "--db", s(&db)], vec!["cancel", "--db", s(&db), "x"]] {
        let out = disco(&args);
        assert!(!out.status.success(), "{args:?}");
        let err = stderr(&out);
        assert!(err.contains("schema version 99") && err.contains(&known), "{args:?}: {err}");
    }
    assert_eq!(std::fs::read(&db).unwrap(), bytes, "the database is unchanged");
}

#[test]
fn a_database_on_a_network_filesystem_is_refused_and_nothing_is_created_there() {
    // bindfs with a FUSE subtype makes a folder that /proc/mounts lists as `fuse.sshfs`.
    let required = std::env::var_os("DISCO_REQUIRE_BINDFS").is_some();
    if Command::new("bindfs").arg("--version").output().is_err() {
        assert!(!required, "bindfs is required here but not installed");
        eprintln!("SKIPPED: bindfs is not installed (`.ci/run` installs it)");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let (src, mnt) = (d.path().join("src"), d.path().join("net"));
    std::fs::create_dir_all(&src).unwrap();
    std::fs::create_dir_all(&mnt).unwrap();
    if !Command::new("bindfs").args(["-o", "subtype=sshfs", s(&src), s(&mnt)]).status().unwrap().success() {
        assert!(!required, "bindfs is required here but cannot mount");
        eprintln!("SKIPPED: cannot mount with bindfs here");
        return;
    }
    struct Unmount<'a>(&'a Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = Command::new("fusermount").args(["-u", s(self.0)]).status();
            let _ = Command::new("umount").args(["-l", s(self.0)]).status();
        }
    }
    let _u = Unmount(&mnt);
    let c = tiny(d.path());
    let db = mnt.join("r.sqlite");
    for args in [vec!["run", s(&c), "--db", s(&db)], vec!["submit", s(&c), "--db", s(&db)], vec!["status", "--db", s(&db)]] {
        let out = disco(&args);
        assert!(!out.status.success(), "{args:?}");
        let err = stderr(&out);
        assert!(err.contains("network filesystem") && err.contains("fuse.sshfs"), "{args:?}: {err}");
    }
    assert!(tree(&src).is_empty(), "nothing created: {:?}", tree(&src));
}

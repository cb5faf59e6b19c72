//! Campaign parsing, expansion and identity.

use std::path::Path;

use disco_runner::spec::Fidelity;
use disco_runner::{Campaign, CampaignError};

const BASE: &str = r#"
[campaign]
name = "t"
seed = 7
fidelity = "draft"

[sample]
distribution = "thesis-1000"
sigma_n = -2.0e6

[material]
mu = 0.5
kn_r = 3.75e10

[extract]
every = 500

[load_paths.pure-shear]
stages = [
  { name = "shear", strain_rate = { e12 = 1e-6 }, servo = { mean = "sigma_n" }, end = { eps_t = 0.1 } },
]

[load_paths.biaxial]
stages = [
  { name = "compress", strain_rate = { e22 = -1e-6 }, servo = { s11 = "sigma_n" }, end = { eps_t = 0.1, max_cycles = 300000 } },
]

[load_paths.unload-reload]
[[load_paths.unload-reload.stages]]
name = "unload"
servo = { s11 = "sigma_n", s22 = "sigma_n", s12 = 0 }
end = { servo_reached = true, max_cycles = 20000 }
[[load_paths.unload-reload.stages]]
name = "reload"
strain_rate = { e12 = 1e-6 }
servo = { mean = "sigma_n" }
end = { d_eps_t = 0.02 }

[load_paths.cyclic]
[[load_paths.cyclic.stages]]
name = "shear"
strain_rate = { e12 = 1e-6 }
servo = { mean = "sigma_n" }
end = { eps_t = 0.05 }
[[load_paths.cyclic.stages]]
use = "unload-reload"
times = 2
"#;

const MATRIX: &str = r#"
[[matrix]]
mu = [0, 0.1, 0.25, 0.5]
load_path = ["pure-shear", "biaxial"]
zip = [{ kn_r = [3.75e10, 3.75e11], cycles_scale = [1, 3.16] }]

[[job]]
test = "1003"
load_path = "pure-shear"
mu = 0.5
[[job]]
test = 1011
load_path = "pure-shear"
mu = 0.50
remarks = "same parameters as 1003, a distinct run"
[[job]]
test = "1013"
load_path = "cyclic"
mu = 0.5
remarks = "including unload/reload cycle"
"#;

fn parse(src: &str) -> Result<Campaign, CampaignError> {
    Campaign::parse(src, Path::new("camp.toml"), None)
}

#[test]
fn matrix_4x2x2_plus_3_rows_is_19_jobs_with_stable_ids() {
    let c = parse(&format!("{BASE}{MATRIX}")).unwrap();
    assert_eq!(c.jobs.len(), 19);
    let ids: std::collections::BTreeSet<_> = c.jobs.iter().map(|j| j.id.clone()).collect();
    assert_eq!(ids.len(), 19, "ids are unique");
    // Product order: axes alphabetically (load_path outermost, then mu), zips innermost.
    let j0 = &c.jobs[0];
    assert_eq!((j0.load_path.as_str(), j0.material.mu, j0.material.kn_r), ("pure-shear", 0.0, 3.75e10));
    let j1 = &c.jobs[1];
    assert_eq!((j1.load_path.as_str(), j1.material.kn_r, j1.cycles_scale), ("pure-shear", 3.75e11, 3.16));
    let j2 = &c.jobs[2];
    assert_eq!((j2.load_path.as_str(), j2.material.mu), ("pure-shear", 0.1));
    assert_eq!((c.jobs[8].load_path.as_str(), c.jobs[8].material.mu), ("biaxial", 0.0));
    let mut combos: Vec<(String, String, String)> = c.jobs[..16]
        .iter()
        .map(|j| (j.load_path.clone(), format!("{}", j.material.mu), format!("{}/{}", j.material.kn_r, j.cycles_scale)))
        .collect();
    combos.sort();
    combos.dedup();
    assert_eq!(combos.len(), 16);
    for j in &c.jobs[..16] {
        assert!(j.params.contains_key("mu") && j.params.contains_key("kn_r") && j.params.contains_key("cycles_scale"));
        assert!(j.test.is_none());
    }
    let t: Vec<_> = c.jobs[16..].iter().map(|j| j.test.clone().unwrap()).collect();
    assert_eq!(t, ["1003", "1011", "1013"]);
    // Defaults applied, servo "sigma_n" resolved.
    let j = &c.jobs[16];
    assert_eq!(j.seed, 7);
    assert_eq!(j.sample.sigma_n, -2.0e6);
    assert_eq!(j.stages[0].servo.unwrap().mean, Some(-2.0e6));
    assert_eq!(j.stages[0].extract_every, Some(500));
    assert!(j.stages[0].stop_if_dynamic);
    // 1013: shear + 2 × (unload, reload).
    let names: Vec<_> = c.jobs[18].stages.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["shear", "unload", "reload", "unload", "reload"]);
    assert_eq!(c.jobs[18].stages[1].servo.unwrap().s12, Some(0.0));
    // Pinned: ids must never change across builds/platforms (FNV-1a of canonical JSON).
    // If this fails after an intentional JobSpec change, every stored job changes identity.
    let pinned: Vec<(&str, &str)> = c.jobs[16..18].iter().map(|j| (j.test.as_deref().unwrap(), j.id.as_str())).collect();
    assert_eq!(pinned, PINNED);
    // Reparsing gives the same ids.
    let c2 = parse(&format!("{BASE}{MATRIX}")).unwrap();
    assert_eq!(c.jobs.iter().map(|j| &j.id).collect::<Vec<_>>(), c2.jobs.iter().map(|j| &j.id).collect::<Vec<_>>());
    // check table carries the swept parameters.
    let t = c.check_table();
    assert_eq!(&t.columns[..5], ["job", "test", "load_path", "mu", "kn_r"]);
    assert!(t.columns.contains(&"cycles_scale".to_string()));
    assert_eq!(t.rows.len(), 19);
}

/// Re-pinned when the study re-chose the presets (issue 9): a job's resolved numerical knobs
/// are part of its spec, and this draft campaign's knobs changed with the draft preset (and
/// again when every preset took strain tracking, `track_cycles`, and when the second study
/// took draft's global damping off).
const PINNED: &[(&str, &str)] = &[("1003", "f9bbd87d3600"), ("1011", "58f58274df1e")];

fn one_job(extra_job: &str) -> Campaign {
    parse(&format!("{BASE}\n[[job]]\nload_path = \"pure-shear\"\n{extra_job}\n")).unwrap()
}

#[test]
fn a_job_that_differs_only_in_its_labels_is_named_as_a_repeat() {
    let rows = |second: &str| {
        parse(&format!(
            "{BASE}\n[[job]]\ntest = \"a\"\nload_path = \"pure-shear\"\n[[job]]\ntest = \"b\"\nload_path = \"biaxial\"\n\
             [[job]]\ntest = \"c\"\nload_path = \"pure-shear\"\n{second}\n"
        ))
        .unwrap()
    };
    let c = rows("");
    assert_eq!(c.jobs.len(), 3, "distinct test labels are distinct jobs");
    assert_eq!(c.repeats(), vec![(0, 2)]);
    let notes = c.repeat_notes();
    assert_eq!(notes.len(), 1);
    assert!(notes[0].starts_with("test c (job ") && notes[0].contains("of test a (job ") && notes[0].contains("sample_seed"), "{}", notes[0]);
    // Another realization, another friction, or other numerics: not a repeat.
    for other in ["sample_seed = 8", "mu = 0.25", "dt_fraction = 0.1"] {
        assert!(rows(other).repeats().is_empty(), "{other}");
    }
    // The same stages under another load path's name are the same test.
    let renamed = BASE.replace("[load_paths.biaxial]", "[load_paths.shear-again]\nstages = [\n  { name = \"shear\", strain_rate = { e12 = 1e-6 }, servo = { mean = \"sigma_n\" }, end = { eps_t = 0.1 } },\n]\n\n[load_paths.biaxial]");
    let c = parse(&format!("{renamed}\n[[job]]\ntest = \"a\"\nload_path = \"pure-shear\"\n[[job]]\ntest = \"d\"\nload_path = \"shear-again\"\n")).unwrap();
    assert_eq!(c.repeats(), vec![(0, 1)]);
}

/// A job's shared stages are the most first stages it has in common with another job, kept
/// where another job shares as many (they are stored at that one stage end); a repeat shares
/// all of them.
#[test]
fn jobs_that_begin_with_the_same_stages_share_them_where_another_shares_as_many() {
    let stage = |n: &str, eps: f64| format!("{{ name = \"{n}\", strain_rate = {{ e12 = 1e-6 }}, servo = {{ mean = \"sigma_n\" }}, end = {{ eps_t = {eps} }} }}");
    let (a, b, c, d) = (stage("a", 0.02), stage("b", 0.04), stage("c", 0.06), stage("d", 0.05));
    let paths = format!(
        "[load_paths.ab]\nstages = [{a}, {b}]\n[load_paths.abc]\nstages = [{a}, {b}, {c}]\n[load_paths.ad]\nstages = [{a}, {d}]\n\
         [load_paths.a-shorter]\nstages = [{}]\n",
        stage("a", 0.01)
    );
    let jobs = |rows: &[(&str, &str)]| {
        let rows: String = rows.iter().map(|(t, p)| format!("[[job]]\ntest = \"{t}\"\nload_path = \"{p}\"\n")).collect();
        parse(&format!("{BASE}\n{paths}\n{rows}")).unwrap()
    };
    let c = jobs(&[("1", "ab"), ("2", "abc"), ("3", "ad"), ("4", "a-shorter"), ("5", "pure-shear")]);
    let shared: Vec<Option<usize>> = c.jobs.iter().map(|j| j.shared_stages).collect();
    assert_eq!(shared, [Some(2), Some(2), None, None, None]);
    assert_eq!(c.jobs[0].prefix_key(2), c.jobs[1].prefix_key(2));
    assert_ne!(c.jobs[0].prefix_key(2), c.jobs[1].prefix_key(3));
    let notes = c.repeat_notes();
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(notes[0].starts_with("test 1 (job ") && notes[0].contains("test 2 (job ") && notes[0].contains("(`a`, `b`)"), "{}", notes[0]);
    // Another friction is another run: nothing shared.
    let c = parse(&format!("{BASE}\n{paths}\n[[job]]\ntest = \"1\"\nload_path = \"ab\"\n[[job]]\ntest = \"2\"\nload_path = \"abc\"\nmu = 0.3\n")).unwrap();
    assert!(c.jobs.iter().all(|j| j.shared_stages.is_none()));
    // A repeat shares all its stages, and the note says it is a repeat, not a shared start.
    let c = jobs(&[("1", "ab"), ("2", "ab")]);
    assert_eq!(c.jobs.iter().map(|j| j.shared_stages).collect::<Vec<_>>(), [Some(2), Some(2)]);
    let notes = c.repeat_notes();
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(notes[0].contains("repeats its results") && notes[0].contains("run once"), "{}", notes[0]);
    // The id does not depend on what the campaign shares.
    assert_eq!(jobs(&[("1", "ab")]).jobs[0].id, c.jobs[0].id);
}

#[test]
fn number_spelling_does_not_change_identity_but_values_do() {
    let a = one_job("mu = 0.1");
    let b = one_job("mu = 0.10");
    let c = one_job("mu = 1e-1");
    assert_eq!(a.jobs[0].id, b.jobs[0].id);
    assert_eq!(a.jobs[0].id, c.jobs[0].id);
    let d = one_job("mu = 0.11");
    assert_ne!(a.jobs[0].id, d.jobs[0].id);
    // Integer vs float spelling of the same number.
    assert_eq!(one_job("mu = 0").jobs[0].id, one_job("mu = 0.0").jobs[0].id);
    // A default written explicitly is the same job; remarks are not identity.
    assert_eq!(one_job("mu = 0.5").jobs[0].id, one_job("").jobs[0].id);
    assert_eq!(one_job("kn_r = 3.75e10").jobs[0].id, one_job("remarks = \"x\"").jobs[0].id);
    // Campaign name is not identity.
    let renamed = Campaign::parse(
        &format!("{}\n[[job]]\nload_path = \"pure-shear\"\n", BASE.replace("name = \"t\"", "name = \"other\"")),
        Path::new("x.toml"),
        None,
    )
    .unwrap();
    assert_eq!(renamed.jobs[0].id, one_job("").jobs[0].id);
    // Fidelity override is a different job.
    let f = Campaign::parse(&format!("{BASE}\n[[job]]\nload_path = \"pure-shear\"\n"), Path::new("x.toml"), Some(disco_runner::Fidelity::Reference)).unwrap();
    assert_ne!(f.jobs[0].id, one_job("").jobs[0].id);
    // Changing the load path's stages changes the job.
    let e = parse(&format!("{}\n[[job]]\nload_path = \"pure-shear\"\n", BASE.replace("eps_t = 0.1 } },", "eps_t = 0.2 } },"))).unwrap();
    assert_ne!(e.jobs[0].id, one_job("").jobs[0].id);
}

/// Error text of a bad file, asserting it has `camp.toml:LINE:COL:`.
fn err_at(src: &str) -> (usize, usize, String) {
    let e = parse(src).expect_err("must be rejected");
    let s = e.to_string();
    match e {
        CampaignError::At { line, col, msg, .. } => {
            assert!(s.starts_with(&format!("camp.toml:{line}:{col}: ")), "{s}");
            (line, col, msg)
        }
        other => panic!("not located: {other}"),
    }
}

fn line_of(src: &str, needle: &str) -> usize {
    src.lines().position(|l| l.contains(needle)).expect("needle") + 1
}

#[test]
fn bad_files_name_line_and_column() {
    // Unknown key in a stage (serde deny_unknown_fields).
    let src = BASE.replace("end = { d_eps_t = 0.02 }", "end = { d_eps_t = 0.02 }\nspeed = 3");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "speed = 3"), "{m}");
    assert!(m.contains("speed"), "{m}");

    // Unknown key in a defaults table.
    let src = BASE.replace("kn_r = 3.75e10", "kn_r = 3.75e10\nfriction = 0.3");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "friction = 0.3"));
    assert!(m.contains("friction"), "{m}");

    // Wrong type.
    let src = BASE.replace("mu = 0.5", "mu = \"high\"");
    let (l, c, m) = err_at(&src);
    assert_eq!((l, c), (line_of(&src, "mu = \"high\""), 6), "{m}");
    assert!(m.contains("number"), "{m}");

    // μ < 0 in a job row.
    let src = format!("{BASE}[[job]]\nload_path = \"pure-shear\"\nmu = -0.1\n");
    let (l, c, m) = err_at(&src);
    assert_eq!((l, c), (line_of(&src, "mu = -0.1"), 6));
    assert!(m.contains("mu") && m.contains("≥ 0"), "{m}");

    // μ < 0 inside a matrix list.
    let src = format!("{BASE}[[matrix]]\nload_path = [\"pure-shear\"]\nmu = [0.1, -0.2]\n");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "mu = [0.1, -0.2]"), "{m}");

    // Missing end condition (empty end table, and no end at all).
    let src = BASE.replace("end = { eps_t = 0.05 }", "end = { }");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "end = { }"));
    assert!(m.contains("no end condition"), "{m}");
    let src = BASE.replace("end = { eps_t = 0.05 }\n", "");
    let (_, _, m) = err_at(&src);
    assert!(m.contains("no end condition"), "{m}");

    // Unknown load path.
    let src = format!("{BASE}[[job]]\ntest = \"9\"\nload_path = \"pure-sheer\"\n");
    let (l, c, m) = err_at(&src);
    assert_eq!((l, c), (line_of(&src, "pure-sheer"), 13));
    assert!(m.contains("unknown load path `pure-sheer`"), "{m}");

    // Zip groups of unequal length.
    let src = format!("{BASE}[[matrix]]\nload_path = \"biaxial\"\nzip = [{{ kn_r = [1e10, 2e10], cycles_scale = [1] }}]\n");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "zip = ["));
    assert!(m.contains("unequal"), "{m}");

    // Unknown matrix parameter, bad servo target, radius ≤ 0, bad fidelity.
    let src = format!("{BASE}[[matrix]]\nload_path = [\"biaxial\"]\nfrobs = [1]\n");
    let (_, _, m) = err_at(&src);
    assert!(m.contains("frobs"), "{m}");
    let src = BASE.replace("servo = { mean = \"sigma_n\" }, end = { eps_t = 0.1 }", "servo = { mean = \"sigma_x\" }, end = { eps_t = 0.1 }");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "sigma_x"));
    let src = BASE.replace("distribution = \"thesis-1000\"", "radii = [{ r = 1.0, n = 10 }, { r = -0.5, n = 3 }]");
    let (l, _, m2) = err_at(&src);
    assert_eq!(l, line_of(&src, "radii ="), "{m2}");
    assert!(m2.contains("radius must be a finite number > 0"), "{m2} / {m}");
    let src = BASE.replace("fidelity = \"draft\"", "fidelity = \"best\"");
    let (l, _, _) = err_at(&src);
    assert_eq!(l, line_of(&src, "\"best\""));

    // TOML syntax error.
    let (l, _, _) = err_at("[campaign]\nname = \"x\"\nseed = = 3\n");
    assert_eq!(l, 3);
}

#[test]
fn table_5_1_example_expands_to_16_tests() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/table-5-1.toml");
    let c = Campaign::load(&p, None).unwrap();
    let tests: Vec<_> = c.jobs.iter().map(|j| j.test.clone().unwrap()).collect();
    assert_eq!(
        tests,
        ["1003", "1005", "1006", "1007", "1008", "1009", "1011", "1013", "1015", "1017", "1018", "1022", "1024", "1025", "1031", "501"]
    );
    let j = |t: &str| c.jobs.iter().find(|j| j.test.as_deref() == Some(t)).unwrap();
    assert_eq!(j("1015").sample.k0, 1.5);
    assert_eq!(j("1022").material.kn_r, 3.75e11);
    assert_eq!(j("1006").material.mu, 0.0);
    assert_eq!(j("501").sample.source, "gap-graded-500");
    assert_eq!(j("1013").stages.len(), 3);
    assert_eq!(j("1003").sample_key(), j("1011").sample_key());
    assert_ne!(j("1003").id, j("1011").id);
    let s = j("1015").stages[0].servo.unwrap();
    assert_eq!((s.s11, s.s22), (Some(-2.0e6), Some(-2.0e6)));
    // Every fidelity of a job starts from the same sample (but is another job).
    let draft = Campaign::load(&p, Some(Fidelity::Draft)).unwrap();
    let d = draft.jobs.iter().find(|j| j.test.as_deref() == Some("1003")).unwrap();
    assert_eq!(d.sample_key(), j("1003").sample_key());
    assert_ne!(d.id, j("1003").id);
}

/// The last compaction stage runs at the job's μ, so jobs that differ only in μ start from
/// different samples (and the key says which).
#[test]
fn the_sample_key_includes_friction_and_the_sample_format() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/table-5-1.toml");
    let c = Campaign::load(&p, None).unwrap();
    let j = |t: &str| c.jobs.iter().find(|j| j.test.as_deref() == Some(t)).unwrap();
    let (a, b) = (j("1003"), j("1006"));
    assert_eq!(a.sample, b.sample);
    assert_ne!(a.material.mu, b.material.mu);
    assert_ne!(a.sample_key(), b.sample_key());
    assert!(a.sample_key().ends_with(&format!("-mu{}-v{}", a.material.mu, disco_runner::spec::SAMPLE_FORMAT)));
}

#[test]
fn snapshot_schedules_parse_and_leave_other_ids_alone() {
    use disco_runner::Snapshots;
    let src = format!("{BASE}{MATRIX}");
    let plain = Campaign::parse(&src, Path::new("t.toml"), None).unwrap();
    assert!(plain.jobs.iter().all(|j| j.extract.snapshots == Snapshots::None));
    for (value, want) in [
        ("\"stage_end\"", Snapshots::StageEnd),
        ("\"all\"", Snapshots::Every(1)),
        ("5", Snapshots::Every(5)),
        ("[0.1, 0.02, 0.02]", Snapshots::EpsT(vec![0.02, 0.1])),
    ] {
        let with = src.replace("every = 500", &format!("every = 500\nsnapshots = {value}"));
        let c = Campaign::parse(&with, Path::new("t.toml"), None).unwrap();
        assert!(c.jobs.iter().all(|j| j.extract.snapshots == want), "{value}");
        // Snapshots are part of what a job stores, so of its identity; "none" is not written.
        assert!(c.jobs.iter().zip(&plain.jobs).all(|(a, b)| a.id != b.id), "{value}");
    }
    let none = src.replace("every = 500", "every = 500\nsnapshots = \"none\"");
    let c = Campaign::parse(&none, Path::new("t.toml"), None).unwrap();
    assert_eq!(c.jobs.iter().map(|j| &j.id).collect::<Vec<_>>(), plain.jobs.iter().map(|j| &j.id).collect::<Vec<_>>());

    for bad in ["\"sometimes\"", "0", "[0.1, -0.2]", "[]", "true"] {
        let with = src.replace("every = 500", &format!("every = 500\nsnapshots = {bad}"));
        let (l, _, m) = err_at(&with);
        assert_eq!(l, line_of(&with, &format!("snapshots = {bad}")), "{bad}: {m}");
        assert!(m.contains("snapshots") && m.contains("stage_end"), "{bad}: {m}");
    }
}

#[test]
fn numerical_knobs_override_the_preset_and_are_part_of_the_job() {
    use disco_runner::numerics::{DampingForm, Numerics};
    // BASE is a draft campaign: no override gives the draft preset exactly.
    let plain = one_job("");
    assert_eq!(plain.jobs[0].numerics, Numerics::preset(Fidelity::Draft));
    // One knob per job row, the rest from the preset; every change is another job.
    let j = one_job("alpha = 0.01\ndamping = \"mean-strain\"");
    let n = j.jobs[0].numerics;
    assert_eq!((n.damping, n.alpha), (DampingForm::MeanStrain, 0.01));
    assert_eq!(n.dt_fraction, Numerics::preset(Fidelity::Draft).dt_fraction);
    assert_ne!(j.jobs[0].id, plain.jobs[0].id);
    // A [numerics] table sets them for every job; a job row still overrides it.
    let src = format!("{BASE}\n[numerics]\ndt_fraction = 0.1\nrate_factor = 0.5\n[[job]]\nload_path = \"pure-shear\"\nrate_factor = 0.25\n");
    let c = parse(&src).unwrap();
    assert_eq!((c.jobs[0].numerics.dt_fraction, c.jobs[0].numerics.rate_factor), (0.1, 0.25));
    // [steady] settings reach the job's rule.
    let c = parse(&format!("{BASE}\n[steady]\nmin_eps_t = 0.15\nmin_span = 0.05\n[[job]]\nload_path = \"pure-shear\"\n")).unwrap();
    assert_eq!((c.jobs[0].steady.min_eps_t, c.jobs[0].steady.min_span), (0.15, 0.05));
}

#[test]
fn knobs_outside_their_stable_range_are_refused_where_they_are_written() {
    let src = format!("{BASE}\n[[job]]\nload_path = \"pure-shear\"\ndt_fraction = 0.7\n");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "dt_fraction = 0.7"), "{m}");
    assert!(m.contains("dt_fraction = 0.7") && m.contains("servo"), "{m}");
    // The ranges are dem's (stability.rs): global damping that carries the stress itself.
    let src = format!("{BASE}\n[numerics]\nalpha = 0.5\n[[job]]\nload_path = \"pure-shear\"\n");
    let (l, _, m) = err_at(&src);
    assert_eq!(l, line_of(&src, "alpha = 0.5"), "{m}");
    assert!(m.contains("body force"), "{m}");
    let src = format!("{BASE}\n[numerics]\ndamping = \"viscous\"\n");
    let (_, _, m) = err_at(&src);
    assert!(m.contains("\"absolute\", \"mean-strain\", \"local\""), "{m}");
    let src = format!("{BASE}\n[numerics]\nspeed = 2\n");
    let (_, _, m) = err_at(&src);
    assert!(m.contains("unknown key `speed` in [numerics]"), "{m}");
    let src = format!("{BASE}\n[steady]\nbatches = 1\n[[job]]\nload_path = \"pure-shear\"\n");
    let (_, _, m) = err_at(&src);
    assert!(m.contains("batches"), "{m}");
}

#[test]
fn a_shared_sample_is_one_sample_for_every_friction() {
    let shared = format!(
        "{}\n[[matrix]]\nload_path = \"pure-shear\"\nmu = [0, 0.25, 0.5]\n",
        BASE.replace("sigma_n = -2.0e6\n", "sigma_n = -2.0e6\npolicy = \"shared\"\nprep_mu = 0.5\n")
    );
    let c = parse(&shared).unwrap();
    let keys: std::collections::BTreeSet<String> = c.jobs.iter().map(|j| j.sample_key()).collect();
    assert_eq!(keys.len(), 1, "{keys:?}");
    assert!(c.jobs.iter().all(|j| j.prep_mu() == 0.5));
    // The default: one sample per μ.
    let per_mu = parse(&format!("{BASE}\n[[matrix]]\nload_path = \"pure-shear\"\nmu = [0, 0.25, 0.5]\n")).unwrap();
    let keys: std::collections::BTreeSet<String> = per_mu.jobs.iter().map(|j| j.sample_key()).collect();
    assert_eq!(keys.len(), 3);
    // A shared policy without its friction, or a friction without the policy, is refused.
    let (_, _, m) = err_at(&shared.replace("prep_mu = 0.5\n", ""));
    assert!(m.contains("needs `prep_mu`"), "{m}");
    let (_, _, m) = err_at(&shared.replace("policy = \"shared\"\n", ""));
    assert!(m.contains("set `policy = \"shared\"`"), "{m}");
}

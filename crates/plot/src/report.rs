//! `disco report`: one self-contained HTML page per campaign — every figure inline SVG, the
//! styles in the page, no scripts, nothing fetched — so it opens offline and can be mailed.
//!
//! Contents: the campaign(s) and their files, the job index (status, φ_max, φ_∞), the
//! friction-angle table and figure, overlays of the jobs of each load path, then one
//! collapsible section per job (parameters, stages, history figures, rose diagrams at the
//! first extract, the peak and the end, the force chains of its last snapshot), and a closing
//! section on how each number was obtained. Tables are printed with the columns the database
//! has, so columns added by later versions show up without a change here.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use disco_runner::query::{self, CampaignRow, JobRow};
use disco_runner::results::StageEvent;
use disco_runner::table::Table;
use serde_json::Value;
use sqlx::SqlitePool;

use crate::canvas::svg;
use crate::chart::Grid;
use crate::data::{self, Pick};
use crate::forces::ForceChains;
use crate::history::{self, JobFacts};
use crate::rose::Roses;
use crate::style::{number, short};
use crate::{Result, friction, overlay};

/// Everything the page shows, read from the database first (then drawn without it).
pub struct ReportData {
    pub db_name: String,
    pub campaigns: Vec<CampaignRow>,
    pub status: Table,
    pub friction: Table,
    pub jobs: Vec<JobData>,
}

pub struct JobData {
    pub row: JobRow,
    pub extracts: Table,
    pub facts: JobFacts,
    pub stages: Vec<StageEvent>,
    pub roses: Vec<crate::rose::Column>,
    pub snapshots: Table,
    pub snapshot: Option<(disco_runner::Snapshot, String)>,
}

/// Read what the report needs (of one campaign's jobs, or all).
pub async fn gather(pool: &SqlitePool, db_name: &str, campaign: Option<&str>) -> Result<ReportData> {
    let mut campaigns = query::campaigns(pool).await?;
    if let Some(c) = campaign {
        campaigns.retain(|r| r.name == c);
        if campaigns.is_empty() {
            let all: Vec<String> = query::campaigns(pool).await?.into_iter().map(|c| c.name).collect();
            return crate::data_err(format!("no campaign `{c}` in {db_name} (it has: {})", all.join(", ")));
        }
    }
    let status = query::status(pool, campaign).await?;
    let friction = data::friction_table(pool, campaign).await?;
    let mut jobs = Vec::new();
    for row in query::jobs(pool, campaign).await? {
        let extracts = query::extracts(pool, &row.id).await?;
        let facts = data::facts(pool, &row.id).await?;
        let stages = query::stages(pool, &row.id).await?;
        let roses = if extracts.rows.is_empty() {
            Vec::new()
        } else {
            let picks = data::pick_rows(&extracts, &Pick::Default, "extracts", data::default_rose_rows)?;
            data::rose_columns(pool, &row.id, &extracts, &picks).await?
        };
        let snapshots = disco_runner::snapshot::list(pool, &row.id).await?;
        let snapshot =
            if snapshots.rows.is_empty() { None } else { Some(data::pick_snapshot(pool, &row, &Pick::Default).await?) };
        jobs.push(JobData { row, extracts, facts, stages, roses, snapshots, snapshot });
    }
    if jobs.is_empty() {
        return crate::data_err(format!("there are no jobs in {db_name}"));
    }
    Ok(ReportData { db_name: db_name.to_string(), campaigns, status, friction, jobs })
}

/// HTML-escape text.
fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            _ => o.push(c),
        }
    }
    o
}

/// An SVG made to scale with the page (plotters writes fixed width/height).
fn inline(svg: String, alt: &str) -> String {
    let head_end = svg.find('>').unwrap_or(0);
    let head = &svg[..head_end];
    let dim = |name: &str| {
        let from = head.find(&format!("{name}=\""))? + name.len() + 2;
        head[from..from + head[from..].find('"')?].parse::<f64>().ok()
    };
    let body = match (dim("width"), dim("height"), head.contains("viewBox")) {
        (Some(w), Some(h), false) => {
            format!("<svg viewBox=\"0 0 {w} {h}\" role=\"img\" aria-label=\"{}\" style=\"max-width:{w}px\"{}", esc(alt), &svg[4..])
        }
        _ => svg,
    };
    format!("<figure class=\"fig\">{body}</figure>\n")
}

fn figure_or_note(r: Result<String>, alt: &str) -> String {
    match r {
        Ok(s) => inline(s, alt),
        Err(e) => format!("<p class=\"note missing\">No {} figure: {}</p>\n", esc(alt), esc(&e.to_string())),
    }
}

/// A cell as text: numbers to 4 significant digits, radians left as stored.
fn cell(v: &Value) -> String {
    match v {
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) if n.is_i64() || n.is_u64() => n.to_string(),
        Value::Number(n) => n.as_f64().map(|x| {
            if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) { format!("{x:.3e}") } else { format!("{:.4}", x).trim_end_matches('0').trim_end_matches('.').to_string() }
        }).unwrap_or_default(),
        other => other.to_string(),
    }
}

/// A table of `t`'s columns (all, or `only` in that order where present); `link` makes the
/// `job` column a link to the job's section.
fn html_table(t: &Table, only: Option<&[&str]>, link: bool) -> String {
    let cols: Vec<usize> = match only {
        Some(names) => names.iter().filter_map(|n| t.columns.iter().position(|c| c == n)).collect(),
        None => (0..t.columns.len()).collect(),
    };
    let mut o = String::from("<div class=\"scroll\"><table>\n<thead><tr>");
    for &c in &cols {
        let _ = write!(o, "<th>{}</th>", esc(&t.columns[c]));
    }
    o.push_str("</tr></thead>\n<tbody>\n");
    for r in &t.rows {
        o.push_str("<tr>");
        for &c in &cols {
            let v = r.get(c).unwrap_or(&Value::Null);
            let text = esc(&cell(v));
            let num = matches!(v, Value::Number(_));
            if link && t.columns[c] == "job" {
                let _ = write!(o, "<td><a href=\"#job-{text}\">{text}</a></td>");
            } else if t.columns[c] == "status" {
                let _ = write!(o, "<td class=\"st-{text}\">{text}</td>");
            } else {
                let _ = write!(o, "<td{}>{text}</td>", if num { " class=\"n\"" } else { "" });
            }
        }
        o.push_str("</tr>\n");
    }
    o.push_str("</tbody></table></div>\n");
    o
}

const STYLE: &str = r#"
:root { --fg:#1b1b1b; --muted:#5a5a5a; --line:#d8d8d8; --accent:#0072b2; }
body { font-family: "DejaVu Sans", "Segoe UI", Helvetica, Arial, sans-serif; color: var(--fg); margin: 0 auto; max-width: 1240px; padding: 0 18px 60px; line-height: 1.45; }
h1 { font-size: 1.6em; margin: 22px 0 4px; } h2 { font-size: 1.25em; border-bottom: 1px solid var(--line); padding-bottom: 3px; margin-top: 28px; }
h3 { font-size: 1.05em; margin: 16px 0 6px; }
.sub, .note { color: var(--muted); } .note { font-size: .92em; }
table { border-collapse: collapse; font-size: .88em; margin: 6px 0 10px; }
th, td { border-bottom: 1px solid var(--line); padding: 3px 8px; text-align: left; white-space: nowrap; }
th { background: #f4f4f4; position: sticky; top: 0; } td.n { text-align: right; font-variant-numeric: tabular-nums; }
.scroll { overflow-x: auto; max-width: 100%; }
.st-done { color: #007a52; } .st-failed { color: #b00020; font-weight: bold; } .st-running, .st-interrupted, .st-queued { color: #a06000; }
details { border: 1px solid var(--line); border-radius: 4px; margin: 8px 0; padding: 0 12px; }
details > summary { cursor: pointer; padding: 8px 0; font-weight: bold; }
details[open] > summary { border-bottom: 1px solid var(--line); margin-bottom: 8px; }
figure.fig { margin: 10px 0; } figure.fig svg { width: 100%; height: auto; display: block; }
pre { background: #f7f7f7; border: 1px solid var(--line); padding: 10px; overflow-x: auto; font-size: .85em; }
dl dt { font-weight: bold; margin-top: 8px; } dl dd { margin-left: 18px; }
nav a { margin-right: 14px; }
"#;

/// Date and time of now, UTC, as `YYYY-MM-DD HH:MM UTC`.
fn now_utc() -> String {
    let s = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0) as i64;
    let (days, rem) = (s.div_euclid(86_400), s.rem_euclid(86_400));
    // Civil from days (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", rem / 3600, rem % 3600 / 60)
}

/// The page.
pub fn render(d: &ReportData) -> Result<String> {
    let mut o = String::with_capacity(1 << 20);
    let title = match d.campaigns.as_slice() {
        [c] => format!("Campaign {}", c.name),
        _ => format!("Results in {}", d.db_name),
    };
    let _ = write!(o, "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{} — disco report</title>\n<style>{STYLE}</style></head><body>\n", esc(&title));
    let _ = writeln!(o, "<h1>{}</h1>", esc(&title));
    for c in &d.campaigns {
        if let Some(desc) = &c.description {
            let _ = writeln!(o, "<p>{}</p>", esc(desc));
        }
    }
    let counts = status_counts(&d.status);
    let _ = writeln!(
        o,
        "<p class=\"sub\">{} jobs ({counts}) in <code>{}</code>; made by disco {} on {}. Every figure is inline SVG; the page needs no network.</p>",
        d.jobs.len(),
        esc(&d.db_name),
        env!("CARGO_PKG_VERSION"),
        now_utc()
    );
    o.push_str("<nav><a href=\"#jobs\">Jobs</a><a href=\"#friction\">Friction angles</a><a href=\"#overlays\">Overlays</a><a href=\"#per-job\">Each job</a><a href=\"#campaign\">Campaign file</a><a href=\"#method\">How the numbers are obtained</a></nav>\n");

    // Job index.
    o.push_str("<h2 id=\"jobs\">Jobs</h2>\n");
    o.push_str(&job_index(d));
    let _ = writeln!(o, "<details><summary>Status table (<code>disco status</code>)</summary>{}</details>", html_table(&d.status, None, true));

    // Friction angles.
    o.push_str("<h2 id=\"friction\">Friction angles</h2>\n");
    o.push_str("<p class=\"note\">φ_max: the peak of sin φ = |σt/σn| (5.5) over the test; φ_∞: its mean over the steady window (see the method section), with its standard error where the database stores one. One row per job (<code>disco query friction-angles</code>).</p>\n");
    o.push_str(&html_table(&d.friction, None, true));
    o.push_str(&figure_or_note(friction::friction_angles(&d.friction, "Friction angles").and_then(|f| svg(&f)), "friction-angle"));

    // Overlays per load path.
    o.push_str("<h2 id=\"overlays\">Overlays</h2>\n<p class=\"note\">The jobs of each load path on one set of axes; the legend names what differs between them.</p>\n");
    let mut by_path: BTreeMap<&str, Vec<&JobData>> = BTreeMap::new();
    for j in &d.jobs {
        by_path.entry(j.row.load_path.as_str()).or_default().push(j);
    }
    for (path, jobs) in &by_path {
        let with: Vec<(&JobRow, &Table)> = jobs.iter().filter(|j| !j.extracts.rows.is_empty()).map(|j| (&j.row, &j.extracts)).collect();
        if with.is_empty() {
            continue;
        }
        let _ = writeln!(o, "<h3>{}</h3>", esc(path));
        let sheet = overlay::overlay(&with, "eps_t", "sin_phi", &format!("sin φ, {path}")).and_then(|s1| {
            let s2 = overlay::overlay(&with, "eps_t", "eps_n", &format!("volumetric strain εn, {path}"))?;
            let mut g = s1.clone();
            g.panels.extend(s2.panels);
            g.cols = 2;
            g.panel = (600, 420);
            Ok(g)
        });
        o.push_str(&figure_or_note(sheet.and_then(|g| svg(&g)), &format!("{path} overlay")));
    }

    // Each job.
    o.push_str("<h2 id=\"per-job\">Each job</h2>\n");
    let open = d.jobs.len() <= 2;
    for j in &d.jobs {
        o.push_str(&job_section(j, open)?);
    }

    // Campaign files.
    o.push_str("<h2 id=\"campaign\">Campaign file</h2>\n");
    for c in &d.campaigns {
        let _ = write!(
            o,
            "<details><summary>{}{}</summary>\n<pre>{}</pre></details>\n",
            esc(&c.name),
            c.path.as_deref().map(|p| format!(" — {}", esc(p))).unwrap_or_default(),
            esc(&c.source)
        );
    }
    o.push_str(METHOD);
    o.push_str("</body></html>\n");
    Ok(o)
}

fn status_counts(t: &Table) -> String {
    let i = t.columns.iter().position(|c| c == "status");
    let mut m: BTreeMap<String, usize> = BTreeMap::new();
    for r in &t.rows {
        if let Some(Value::String(s)) = i.and_then(|i| r.get(i)) {
            *m.entry(s.clone()).or_default() += 1;
        }
    }
    m.iter().map(|(k, v)| format!("{v} {k}")).collect::<Vec<_>>().join(", ")
}

fn friction_of<'a>(d: &'a ReportData, job: &str) -> Option<&'a Vec<Value>> {
    let i = d.friction.columns.iter().position(|c| c == "job")?;
    d.friction.rows.iter().find(|r| r.get(i).and_then(Value::as_str) == Some(job))
}

fn fcol(d: &ReportData, r: Option<&Vec<Value>>, c: &str) -> Option<f64> {
    let i = d.friction.columns.iter().position(|x| x == c)?;
    r?.get(i).and_then(number)
}

fn job_index(d: &ReportData) -> String {
    let mut o = String::from("<div class=\"scroll\"><table><thead><tr><th>job</th><th>test</th><th>load path</th><th>μ</th><th>kn·r</th><th>sample</th><th>fidelity</th><th>status</th><th>extracts</th><th>φ_max (°)</th><th>φ_∞ (°)</th><th>remarks</th></tr></thead><tbody>\n");
    let si = d.status.columns.iter().position(|c| c == "status");
    for (k, j) in d.jobs.iter().enumerate() {
        let s = &j.row.spec;
        let fr = friction_of(d, &j.row.id);
        let inf = match (fcol(d, fr, "phi_inf_deg"), fcol(d, fr, "phi_inf_se_deg")) {
            (Some(v), Some(se)) => format!("{v:.2} ± {se:.2}"),
            (Some(v), None) => format!("{v:.2}"),
            _ => "–".into(),
        };
        let status = si.and_then(|i| d.status.rows.get(k)?.get(i)).map(cell).unwrap_or_else(|| j.row.status.clone());
        let _ = writeln!(
            o,
            "<tr><td><a href=\"#job-{id}\">{id}</a></td><td>{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{:e}</td><td>{}</td><td>{}</td><td class=\"st-{st}\">{st}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{inf}</td><td>{}</td></tr>",
            esc(j.row.test.as_deref().unwrap_or("–")),
            esc(&j.row.load_path),
            s.material.mu,
            s.material.kn_r,
            esc(&data::sample_label(s)),
            s.fidelity.as_str(),
            j.extracts.rows.len(),
            fcol(d, fr, "phi_max_deg").map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into()),
            esc(s.remarks.as_deref().unwrap_or("")),
            id = esc(&j.row.id),
            st = esc(&status),
        );
    }
    o.push_str("</tbody></table></div>\n");
    o
}

fn job_section(j: &JobData, open: bool) -> Result<String> {
    let r = &j.row;
    let s = &r.spec;
    let mut o = String::new();
    let name = data::job_name(r);
    let _ = writeln!(
        o,
        "<details id=\"job-{id}\"{}><summary>{} — {} <span class=\"sub\">({id}, {})</span></summary>",
        if open { " open" } else { "" },
        esc(&name),
        esc(s.remarks.as_deref().unwrap_or(&r.load_path)),
        esc(&r.status),
        id = esc(&r.id),
    );
    let _ = writeln!(
        o,
        "<p>Sample {} (σn = {:e}, K0 = {}, seed {}); μ = {}, kn·r = {:e}, ks/kn = {}; fidelity {}; extracts every {} cycles{}, {} orientation bins; snapshots: {}.</p>",
        esc(&data::sample_label(s)),
        s.sample.sigma_n,
        s.sample.k0,
        s.sample.seed,
        s.material.mu,
        s.material.kn_r,
        s.material.ks_over_kn,
        s.fidelity.as_str(),
        s.extract.every.map(|e| e.to_string()).unwrap_or_else(|| "2000 (default)".into()),
        if s.extract.relax { ", relaxed before each" } else { "" },
        s.extract.bins,
        match &s.extract.snapshots {
            disco_runner::Snapshots::None => "none".to_string(),
            disco_runner::Snapshots::StageEnd => "at stage ends".to_string(),
            disco_runner::Snapshots::Every(k) => format!("every {k}th extract and stage ends"),
            disco_runner::Snapshots::EpsT(v) => format!("first extract past εt = {} and stage ends", v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")),
        }
    );
    if !j.stages.is_empty() {
        o.push_str("<table><thead><tr><th>stage</th><th>name</th><th>start cycle</th><th>end cycle</th><th>cycles</th><th>ended by</th></tr></thead><tbody>\n");
        for st in &j.stages {
            let _ = writeln!(
                o,
                "<tr><td class=\"n\">{}</td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                st.index,
                esc(&st.name),
                st.start_cycle,
                st.end_cycle.map(|c| c.to_string()).unwrap_or_else(|| "–".into()),
                st.end_cycle.map(|c| (c - st.start_cycle.min(c)).to_string()).unwrap_or_else(|| "–".into()),
                esc(st.end_reason.as_deref().unwrap_or("(running)")),
            );
        }
        o.push_str("</tbody></table>\n");
    }
    if j.extracts.rows.is_empty() {
        o.push_str("<p class=\"note\">No extracts yet.</p></details>\n");
        return Ok(o);
    }
    if let Some(phi) = j.facts.phi_inf_deg {
        let _ = writeln!(
            o,
            "<p>Steady state: φ_∞ = {phi:.2}°{}{}.</p>",
            j.facts.phi_inf_se_deg.map(|se| format!(" ± {se:.2}° (standard error)")).unwrap_or_default(),
            j.facts.eps_t_window.map(|(a, b)| format!(" over εt = {:.2}–{:.2}%", 100.0 * a, 100.0 * b)).unwrap_or_default()
        );
    } else {
        o.push_str("<p class=\"note\">No steady state was found (φ_∞ undefined): the test ended before the steady-state rule held.</p>\n");
    }
    let caption = name.clone();
    o.push_str("<h3>Histories</h3>\n");
    o.push_str(&figure_or_note(history::sheet(&j.extracts, &j.facts, &caption).and_then(|g: Grid| svg(&g)), "history"));
    o.push_str("<h3>Rose diagrams</h3>\n<p class=\"note\">At the first extract, the peak of sin φ and the last extract (<code>disco plot rose --at CYCLE,… | --eps-t X,…</code> for others).</p>\n");
    o.push_str(&figure_or_note(Roses::new(format!("Rose diagrams, {caption}"), j.roses.clone(), Some(s.material.mu)).and_then(|f| svg(&f)), "rose"));
    o.push_str("<h3>Force chains</h3>\n");
    match &j.snapshot {
        Some((snap, at)) => {
            o.push_str(&figure_or_note(ForceChains::new(format!("Force chains, {caption}, {at}"), snap.clone()).and_then(|f| svg(&f)), "force-chain"));
            let _ = writeln!(o, "<details><summary>Stored snapshots ({})</summary>{}</details>", j.snapshots.rows.len(), html_table(&j.snapshots, None, false));
        }
        None => o.push_str("<p class=\"note\">No configuration stored for this job (campaign <code>[extract] snapshots</code>).</p>\n"),
    }
    let _ = writeln!(o, "<details><summary>Extract table ({} rows)</summary>{}</details>", j.extracts.rows.len(), html_table(&j.extracts, None, false));
    o.push_str("</details>\n");
    let _ = short;
    Ok(o)
}

const METHOD: &str = r#"<h2 id="method">How the numbers are obtained</h2>
<p class="note">Equation numbers are those of Bathurst (1985), <i>A study of stress and anisotropy in idealized granular assemblies</i>. Stresses are tension-positive; angles counter-clockwise from the x axis.</p>
<dl>
<dt>Stress σ and its invariants</dt><dd>σ_ij = (1/V_in) Σ f_i l_j over the contacts of the non-boundary discs (4.16), V_in the boundary polygon inset by one boundary-disc radius; σn = (σ11+σ22)/2, σt = √(((σ11−σ22)/2)² + σ12²), θσ from cos 2θσ = (σ11−σ22)/(2σt) (3.40–3.42). The boundary-force stress (2.5) is stored beside it (sigma_b_*).</dd>
<dt>Strain</dt><dd>From the boundary discs' displacements, accumulated over increments (4.17); εn = ε11+ε22 (volumetric, dilation positive), εt = √((ε11−ε22)² + (ε12+ε21)²) (deviatoric) (4.18).</dd>
<dt>Friction angle</dt><dd>sin φ = |σt/σn| (5.5); φ_max its peak over the test; φ_∞ the mean over the steady window: the longest trailing window of the last stage, spanning ≥ 2% of εt, over which the least-squares trends of sin φ, γ, e, a and a_n predict changes below 0.02, 0.05, 0.005, 0.02 and 0.02.</dd>
<dt>Packing</dt><dd>γ = M_V/N: contact vectors per non-boundary disc carrying load; m_v = M_V/V_in; e = (V − solid area)/solid area; l̄0 the mean contact length; (5.1) m_v = γ/(π l̄0² (1+e)) holds for m_v over V with ⟨r²⟩ for l̄0²: the measured m_v (over V_in, the smaller area) sits above the line drawn with the mean l̄0 by V/V_in and ⟨r²⟩/r̄².</dd>
<dt>Anisotropy</dt><dd>E(θ) = (1/2π)(1 + a cos 2(θ−θa) + b cos 4(θ−θb)) from the contact normals (3.17–3.18); f̄n(θ) = f_n0 (1 + a_n cos 2(θ−θf)), f̄t(θ) = f_n0 (a_w − a_t sin 2(θ−θt)) from the orientation histograms' mean forces (3.22–3.23, via the force tensors 3.30–3.38); a_σ = σt/σn ≈ ½(a + a_n + a_t) when the directions coincide (3.47); the general prediction (3.46) is a_sigma_pred.</dd>
<dt>Rose diagrams</dt><dd>Bars: per orientation bin, E = M_g/(M_V Δθ), the bin's mean normal and shear forces, and μ̄ = |f̄t/f̄n| (5.2); lines: the Fourier fits above with the stored coefficients.</dd>
<dt>Force chains</dt><dd>From a stored snapshot (campaign <code>[extract] snapshots</code>): every disc, every loaded contact as a line between the centres with width ∝ normal force.</dd>
<dt>Quasi-static indicators</dt><dd>max_unbalanced_ratio: the largest out-of-balance force of a free disc over the largest contact force (DISC's criterion, under 1%); mean_unbalanced_ratio: the mean over the mean (PFC's).</dd>
</dl>
"#;

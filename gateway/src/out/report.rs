//! Writing results: JSON run objects, the time-series CSV and the sweep's
//! Markdown report.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::error::GatewayError;
use crate::out::plots::{SweepFigure, capitalise};
use crate::record::{FlightRecord, fields};
use crate::sim::metrics::RunMetrics;
use crate::sim::sweep::SweepResults;

fn out_err(path: &Path, e: std::io::Error) -> GatewayError {
    GatewayError::io(path, "write", e)
}

/// Writes `v` as pretty JSON (non-finite numbers become null), through a
/// temporary file that is synced and renamed into place, so a reader (or
/// a crash) never sees half a file.
pub fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<(), GatewayError> {
    let s = serde_json::to_string_pretty(v).map_err(|source| GatewayError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, (s + "\n").as_bytes())
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, synced,
/// then renamed over it.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GatewayError> {
    use std::io::Write as _;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        out_err(path, e)
    })
}

/// Writes the time series (SI units, angles in rad).
pub fn write_timeseries(path: &Path, samples: &[FlightRecord]) -> Result<(), GatewayError> {
    let mut s = String::with_capacity(samples.len() * 300);
    s.push_str(&fields::csv_header());
    s.push('\n');
    for x in samples {
        fields::csv_row(&mut s, x);
    }
    std::fs::write(path, s).map_err(|e| out_err(path, e))
}

fn num(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}")).unwrap_or_else(|| "—".into())
}

/// One line for the terminal (J figures and the worst smoothness
/// figures, normalised values in brackets).
pub fn metrics_line(m: &RunMetrics) -> String {
    let s = &m.smoothness_summary;
    format!(
        "{}: completed={} crashed={} J_phi={:.4} rad ({}) J_theta={:.4} rad ({}) J_traj={:.2} m ({}) J_xtrack={:.2} m ({}) at_limit={:.1}% cmd_rate/nom={} roughness/nom={}",
        m.label,
        m.completed,
        m.crashed,
        m.j_phi,
        num(m.j_phi_norm),
        m.j_theta,
        num(m.j_theta_norm),
        m.j_traj,
        num(m.j_traj_norm),
        m.j_xtrack,
        num(m.j_xtrack_norm),
        100.0 * s.at_limit_max,
        ratio(s.rate_ratio_max),
        ratio(s.roughness_ratio_max)
    )
}

/// A fraction as a percentage; "—" for an empty window (NaN).
fn pct(v: f64) -> String {
    if v.is_nan() {
        "—".into()
    } else {
        format!("{:.1}", 100.0 * v)
    }
}

fn ratio(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "—".into())
}

fn outcome(m: &RunMetrics) -> &'static str {
    if m.completed {
        "yes"
    } else if m.crashed {
        "crashed"
    } else {
        "no"
    }
}

/// The normalised-metric table (Markdown), with the smoothness columns:
/// the largest fraction of the window any healthy surface spends at a
/// deflection limit, the largest per-surface RMS command rate (°/s) and
/// its ratio to the healthy nominal's, and the largest body-rate roughness
/// ratio (p, q, r). The faulty surface of a fault case is left out of the
/// surface columns.
pub fn table(runs: &[RunMetrics]) -> String {
    let mut s = String::new();
    s.push_str("| α_d | RCAC | fault | wind | completed | J_Φ (rad) | J_Θ (rad) | J_traj (m) | J_Φ/nom | J_Θ/nom | J_traj/nom | max at limit (%) | max cmd rate (°/s) | max cmd rate/nom | max roughness/nom | flagged | θ_Φ end | θ_Θ end |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for m in runs {
        let exclude = m.faulty_surface();
        let worst_rate = m
            .smoothness
            .surfaces
            .to_array()
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != exclude)
            .map(|(_, a)| a.rate_rms_dps)
            .fold(f64::NAN, f64::max);
        let flagged: Vec<&str> = m
            .surface_flagged_at
            .to_array()
            .iter()
            .zip(dbc::Surface::ALL)
            .filter(|(f, _)| f.is_some())
            .map(|(_, s)| s.name())
            .collect();
        let _ = writeln!(
            s,
            "| {:.2} | {} | {} | {} | {} | {:.4} | {:.4} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} | {:.3} | {:.3} |",
            m.alpha_d,
            if m.adaptive { "on" } else { "off" },
            m.fault.as_deref().unwrap_or("none"),
            if m.wind.is_empty() { "—" } else { &m.wind },
            outcome(m),
            m.j_phi,
            m.j_theta,
            m.j_traj,
            num(m.j_phi_norm),
            num(m.j_theta_norm),
            num(m.j_traj_norm),
            pct(m.smoothness_summary.at_limit_max),
            if worst_rate.is_nan() {
                "—".to_string()
            } else {
                format!("{worst_rate:.1}")
            },
            ratio(m.smoothness_summary.rate_ratio_max),
            ratio(m.smoothness_summary.roughness_ratio_max),
            if flagged.is_empty() {
                "—".to_string()
            } else {
                flagged.join(", ")
            },
            m.theta_roll,
            m.theta_pitch
        );
    }
    s
}

/// `report.md`: the table of the sweep (wind and fault of every run) and
/// the figures that [`crate::out::plots::sweep_plots`] drew into the same
/// directory, each linked with its one-line caption, study by study.
pub fn write_sweep_report(
    dir: &Path,
    r: &SweepResults,
    figures: &[SweepFigure],
) -> Result<(), GatewayError> {
    let mut s = String::new();
    s.push_str("# Sweep report\n\n");
    let _ = writeln!(
        s,
        "Mission: catapult launch, climb to 20 m toward T, waypoint, 60 s loiter (R = 65 m, 22 m/s, ~37° bank), landing. Metrics over the mission window (T to the start of the landing leg), normalised by the healthy nominal (α_d = 1, RCAC off). Seed {}. Wall time {:.1} s.\n",
        r.runs.first().map(|m| m.seed).unwrap_or(0),
        r.wall_seconds
    );
    let mut winds: Vec<&str> = Vec::new();
    for m in &r.runs {
        if !winds.contains(&m.wind.as_str()) {
            winds.push(&m.wind);
        }
    }
    let _ = writeln!(
        s,
        "Wind: {}. Faults: {}. Each run's wind and fault are in the table.\n",
        if winds.len() == 1 {
            format!("{} (every run)", winds[0])
        } else {
            winds.join(", ")
        },
        {
            let f: Vec<&str> = r.runs.iter().filter_map(|m| m.fault.as_deref()).collect();
            if f.is_empty() {
                "none".to_string()
            } else {
                let mut d: Vec<&str> = Vec::new();
                f.into_iter().for_each(|x| {
                    if !d.contains(&x) {
                        d.push(x)
                    }
                });
                d.join(", ")
            }
        }
    );
    s.push_str(&table(&r.runs));
    let mut study = "";
    for (k, f) in figures.iter().enumerate() {
        if f.study != study {
            study = &f.study;
            let _ = writeln!(s, "\n## {}", capitalise(&f.study));
        }
        let _ = writeln!(
            s,
            "\n![Figure {n}]({file})\n\n*Figure {n} ([`{file}`]({file})): {c}*",
            n = k + 1,
            c = f.caption,
            file = f.file
        );
    }
    let p = dir.join("report.md");
    std::fs::write(&p, s).map_err(|e| out_err(&p, e))
}

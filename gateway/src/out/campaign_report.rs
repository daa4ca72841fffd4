//! A campaign's `report.md`: the claims checked at their percentile, the
//! per-case percentiles, the weather envelope (when the cases fix the
//! turbulence or the wind), and one distribution figure per normalised
//! metric.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::error::GatewayError;
use crate::out::campaign_dir::Scan;
use crate::out::plots::{ADAPTIVE, GREY, NOMINAL, PlotResult, register_font, text_style, wrap};
use crate::sim::campaign::{Campaign, VARIABLES, fmt_value};
use crate::sim::montecarlo::{METRICS, Summary, sorted_values};

/// The metrics drawn, with their axis labels.
const FIGURES: [(&str, &str); 4] = [
    ("J_traj_norm", "J_traj / paired healthy nominal"),
    ("J_phi_norm", "J_Φ / paired healthy nominal"),
    ("J_theta_norm", "J_Θ / paired healthy nominal"),
    (
        "rate_ratio_max",
        "surface command rate RMS / paired nominal (worst healthy surface)",
    ),
];

fn num(v: Option<f64>) -> String {
    match v {
        Some(x) if x.abs() >= 100.0 => format!("{x:.0}"),
        Some(x) => format!("{x:.3}"),
        None => "∞".into(),
    }
}

fn pct(part: usize, n: usize) -> String {
    if n == 0 {
        "–".into()
    } else {
        format!("{:.1} %", 100.0 * part as f64 / n as f64)
    }
}

fn p(s: &serde_json::Map<String, serde_json::Value>, metric: &str, q: &str) -> Option<f64> {
    s.get(metric)?.get(q)?.as_f64()
}

/// Writes `report.md` and its figures into `dir`.
pub fn write_report(
    dir: &Path,
    c: &Campaign,
    s: &Summary,
    runs: &Scan,
) -> Result<(), GatewayError> {
    let mut r = String::new();
    let _ = writeln!(r, "# Monte Carlo campaign `{}`\n", c.name);
    if !c.description.is_empty() {
        let _ = writeln!(r, "{}\n", c.description.trim());
    }
    let _ = writeln!(
        r,
        "Campaign seed {}, {} runs per case, {} cases: {} of {} runs in this summary{}. Exchange: {}. Each run is normalised by the healthy nominal autopilot (α_d = 1, RCAC off, no fault) flown with the same draws (a paired comparison).\n",
        c.seed,
        c.runs,
        c.cases.len(),
        s.runs,
        s.expected,
        if s.runs < s.expected {
            " (**incomplete**: resume or merge the missing shards)"
        } else {
            ""
        },
        match c.exchange {
            crate::sim::lockstep::Exchange::Frames => "CAN frames",
            crate::sim::lockstep::Exchange::Direct => "direct calls",
        }
    );
    let _ = writeln!(r, "{}\n", s.notes);
    let draws = c.describe_draws();
    if !draws.is_empty() {
        let _ = writeln!(
            r,
            "## Random variables (drawn per run index, shared by every case)\n\n{draws}"
        );
    }
    claims_table(&mut r, s);
    envelope(&mut r, c, s);
    cases_table(&mut r, s);
    let mut why: Vec<(usize, usize)> = Vec::new();
    for run in runs.stats.iter().filter(|r| !r.completed) {
        match why.iter_mut().find(|(k, _)| *k == run.why) {
            Some((_, n)) => *n += 1,
            None => why.push((run.why, 1)),
        }
    }
    if !why.is_empty() {
        r.push_str("\n## Why runs did not complete\n\n| reason | runs |\n|---|---|\n");
        for (k, n) in &why {
            let reason = runs.reasons.get(*k).map_or("?", String::as_str);
            let _ = writeln!(r, "| {reason} | {n} |");
        }
    }
    register_font();
    let sorted = sorted_values(c, &runs.stats);
    r.push_str("\n## Distributions\n");
    for (k, (metric, label)) in FIGURES.iter().enumerate() {
        let file = format!("dist_{metric}.png");
        let path = dir.join(&file);
        let m = METRICS.iter().position(|x| x == metric).unwrap_or(0);
        let values: Vec<&[f64]> = sorted.iter().map(|v| v[m].as_slice()).collect();
        wrap(&path, distribution(&path, c, &values, label))?;
        let _ = writeln!(
            r,
            "\n![Figure {n}]({file})\n\n*Figure {n}: {label}, one dot per run (nominal blue, adaptive red); ticks at p50 (black), p90 (red) and p99 (grey); runs that did not complete drawn at the right edge as ×; the axis is cut at 20.*",
            n = k + 1
        );
    }
    let path = dir.join("report.md");
    std::fs::write(&path, r).map_err(|e| GatewayError::io(&path, "write", e))
}

/// Per case: completion, and p50 / p90 / p99 of every metric.
fn cases_table(r: &mut String, s: &Summary) {
    r.push_str("## Cases\n\nPercentiles p50 / p90 / p99. ∞: the percentile falls on a run that did not complete; n/a: no run counts (for normalised figures: no paired reference completed).\n\n| case | runs | completed | crashed | J_traj_norm | J_phi_norm | J_theta_norm | rate ratio | roughness ratio | at limit | J_traj (m) |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for cs in &s.cases {
        let three = |m: &str| {
            let n = cs
                .metrics
                .get(m)
                .and_then(|v| v.get("n"))
                .and_then(serde_json::Value::as_u64);
            if n == Some(0) {
                return "n/a".to_string();
            }
            format!(
                "{} / {} / {}",
                num(p(&cs.metrics, m, "p50")),
                num(p(&cs.metrics, m, "p90")),
                num(p(&cs.metrics, m, "p99"))
            )
        };
        let _ = writeln!(
            r,
            "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            cs.case,
            cs.n,
            pct(cs.completed, cs.n),
            pct(cs.crashed, cs.n),
            three("J_traj_norm"),
            three("J_phi_norm"),
            three("J_theta_norm"),
            three("rate_ratio_max"),
            three("roughness_ratio_max"),
            three("at_limit_max"),
            three("J_traj"),
        );
    }
}

/// The claims, each on each case it names.
fn claims_table(r: &mut String, s: &Summary) {
    if !s.claims.is_empty() {
        r.push_str("## Claims\n\n| claim | case | runs | value | bound | holds |\n|---|---|---|---|---|---|\n");
        for k in &s.claims {
            let mut b = String::new();
            if let Some(x) = k.claim.min {
                let _ = write!(b, "≥ {x}");
            }
            if let Some(x) = k.claim.max {
                let _ = write!(b, "{}≤ {x}", if b.is_empty() { "" } else { ", " });
            }
            let value = if k.claim.metric == "completed" {
                k.value
                    .map_or("–".into(), |v| format!("{:.1} %", 100.0 * v))
            } else {
                format!("p{} = {}", k.claim.percentile, num(k.value))
            };
            let _ = writeln!(
                r,
                "| {} | `{}` | {} | {value} | {b} | {} |",
                k.claim.text,
                k.case,
                k.n,
                if k.holds { "yes" } else { "**no**" }
            );
        }
        let held = s.claims.iter().filter(|k| k.holds).count();
        let _ = writeln!(r, "\n{held} of {} claims hold.\n", s.claims.len());
    }
}

/// The completion rate per (mode, turbulence, wind speed) over the cases
/// that fix them (the weather envelope), each over its directions.
fn envelope(r: &mut String, c: &Campaign, s: &Summary) {
    let (turb, speed) = (2, 0);
    if !c
        .cases
        .iter()
        .any(|k| k.fixed[turb].is_some() || k.fixed[speed].is_some())
    {
        return;
    }
    let mut rows: Vec<(String, String, String, usize, usize, usize, usize)> = Vec::new();
    for (k, cs) in c.cases.iter().zip(&s.cases) {
        let mode = format!(
            "{} α_d {}",
            if k.adaptive { "adaptive" } else { "nominal" },
            k.alpha_d
        );
        let t = k.fixed[turb].map_or("drawn".into(), |x| fmt_value(&VARIABLES[turb], x));
        let w = k.fixed[speed].map_or("drawn".into(), |x| {
            format!("{} m/s", fmt_value(&VARIABLES[speed], x))
        });
        match rows
            .iter_mut()
            .find(|x| x.0 == mode && x.1 == t && x.2 == w)
        {
            Some(x) => {
                x.3 += 1;
                x.4 += cs.n;
                x.5 += cs.completed;
                x.6 += cs.crashed;
            }
            None => rows.push((mode, t, w, 1, cs.n, cs.completed, cs.crashed)),
        }
    }
    r.push_str("## Weather envelope\n\nCompleted: flown to touch-down and stopped without a crash. Each row gathers the wind directions of one speed.\n\n| autopilot | turbulence | steady wind | directions | runs | completed and landed | crashed |\n|---|---|---|---|---|---|---|\n");
    for (mode, t, w, dirs, n, done, crashed) in rows {
        let _ = writeln!(
            r,
            "| {mode} | {t} | {w} | {dirs} | {n} | {} | {} |",
            pct(done, n),
            pct(crashed, n)
        );
    }
    r.push('\n');
}

/// One row per case: a dot per run, percentile ticks on top. The axis
/// spans the flown values (1 always shown), cut at 20.
fn distribution(path: &Path, c: &Campaign, values: &[&[f64]], label: &str) -> PlotResult {
    let rows = c.cases.len().max(1);
    let row_h: u32 = if rows > 40 { 16 } else { 28 };
    let longest = c
        .cases
        .iter()
        .map(|k| k.name.chars().count())
        .max()
        .unwrap_or(8) as u32;
    let small = rows > 40;
    let label_w: u32 = (longest * if small { 6 } else { 8 } + 16).clamp(120, 760);
    let (w, h) = (label_w + 900, 110 + row_h * rows as u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let finite = || {
        values
            .iter()
            .flat_map(|v| v.iter())
            .copied()
            .filter(|x| x.is_finite())
    };
    let lo = finite().fold(1.0f64, f64::min);
    let hi = finite().fold(1.0f64, f64::max);
    let pad = ((hi - lo) * 0.05).max(0.02);
    let (x0, x1) = ((lo - pad).max(0.0), (hi + pad).min(20.0));
    let (left, right) = root.split_horizontally(label_w);
    let mut chart = ChartBuilder::on(&right)
        .margin(10)
        .x_label_area_size(40)
        .caption(
            format!("{label}   (● nominal  ● adaptive;  | p50  | p90  | p99)"),
            ("sans-serif", 16),
        )
        .build_cartesian_2d(x0..x1, 0.0..rows as f64)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .disable_y_axis()
        .x_labels(12)
        .label_style(("sans-serif", 14))
        .x_desc(label)
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(1.0, 0.0), (1.0, rows as f64)],
        BLACK.mix(0.4),
    )))?;
    let (_, ph) = left.dim_in_pixel();
    let plot_top = 10 + 16 + 10;
    let plot_h = ph as i32 - plot_top - 10 - 40;
    for (i, (k, v)) in c.cases.iter().zip(values).enumerate() {
        let y = rows as f64 - i as f64 - 0.5;
        let color = if k.adaptive { ADAPTIVE } else { NOMINAL };
        for (q, col) in [(50.0, BLACK), (90.0, ADAPTIVE), (99.0, GREY)] {
            if let Some(x) = crate::sim::montecarlo::percentile(v, q).filter(|x| x.is_finite()) {
                let x = x.clamp(x0, x1);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, y - 0.45), (x, y + 0.45)],
                    col.stroke_width(2),
                )))?;
            }
        }
        for (j, x) in v.iter().enumerate() {
            // A deterministic jitter spreads the dots over the row.
            let dy = ((j * 37 % 17) as f64 / 17.0 - 0.5) * 0.6;
            if x.is_finite() {
                chart.draw_series(std::iter::once(Circle::new(
                    (x.clamp(x0, x1), y + dy),
                    3,
                    color.mix(0.6).filled(),
                )))?;
            } else {
                chart.draw_series(std::iter::once(Cross::new(
                    (x1 - (x1 - x0) * 0.005, y + dy),
                    4,
                    color.stroke_width(2),
                )))?;
            }
        }
        let py = plot_top + ((i as f64 + 0.5) / rows as f64 * plot_h as f64) as i32;
        let name = if v.is_empty() {
            format!("{} (no runs)", k.name)
        } else {
            k.name.clone()
        };
        left.draw(&Text::new(
            name,
            (label_w as i32 - 6, py),
            text_style(if small { 10 } else { 13 }, HPos::Right, VPos::Center),
        ))?;
    }
    root.present()?;
    Ok(())
}

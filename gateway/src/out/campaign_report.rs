//! A campaign's `report.md`: the claims checked at their percentile, the
//! per-case percentiles, the weather envelope (when the cases fix the
//! turbulence or the wind), and one distribution figure per normalised
//! metric.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

use crate::error::GatewayError;
use crate::out::plots::{ADAPTIVE, GREY, NOMINAL, PlotResult, register_font, text_style, wrap};
use crate::sim::campaign::{Campaign, VARIABLES, fmt_value};
use crate::sim::montecarlo::{RunRecord, Summary};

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
    runs: &[RunRecord],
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
    r.push_str("## Cases\n\nPercentiles p50 / p90 / p99; ∞: the percentile falls on a run that did not complete.\n\n| case | runs | completed | crashed | J_traj_norm | J_phi_norm | J_theta_norm | rate ratio | at limit | J_traj (m) |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for cs in &s.cases {
        let three = |m: &str| {
            format!(
                "{} / {} / {}",
                num(p(&cs.metrics, m, "p50")),
                num(p(&cs.metrics, m, "p90")),
                num(p(&cs.metrics, m, "p99"))
            )
        };
        let _ = writeln!(
            r,
            "| `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            cs.case,
            cs.n,
            pct(cs.completed, cs.n),
            pct(cs.crashed, cs.n),
            three("J_traj_norm"),
            three("J_phi_norm"),
            three("J_theta_norm"),
            three("rate_ratio_max"),
            three("at_limit_max"),
            three("J_traj"),
        );
    }
    let mut why: Vec<(String, usize)> = Vec::new();
    for run in runs.iter().filter(|r| !r.completed) {
        let key = run.why_ended.split(':').next().unwrap_or("").to_string();
        match why.iter_mut().find(|(k, _)| *k == key) {
            Some((_, n)) => *n += 1,
            None => why.push((key, 1)),
        }
    }
    if !why.is_empty() {
        r.push_str("\n## Why runs did not complete\n\n| reason | runs |\n|---|---|\n");
        for (k, n) in &why {
            let _ = writeln!(r, "| {k} | {n} |");
        }
    }
    register_font();
    r.push_str("\n## Distributions\n");
    for (k, (metric, label)) in FIGURES.iter().enumerate() {
        let file = format!("dist_{metric}.png");
        let path = dir.join(&file);
        wrap(&path, distribution(&path, c, runs, metric, label))?;
        let _ = writeln!(
            r,
            "\n![Figure {n}]({file})\n\n*Figure {n}: {label}, one dot per run (nominal blue, adaptive red); ticks at p50 (black), p90 (red) and p99 (grey); runs that did not complete drawn at the right edge as ×.*",
            n = k + 1
        );
    }
    let path = dir.join("report.md");
    std::fs::write(&path, r).map_err(|e| GatewayError::io(&path, "write", e))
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

/// One row per case: a dot per run, percentile ticks.
fn distribution(
    path: &Path,
    c: &Campaign,
    runs: &[RunRecord],
    metric: &str,
    label: &str,
) -> PlotResult {
    let rows = c.cases.len().max(1);
    let row_h = if rows > 40 { 14 } else { 26 };
    let (w, h) = (1200u32, 90 + row_h * rows as u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let values: Vec<Vec<f64>> = c
        .cases
        .iter()
        .map(|k| {
            let mut v: Vec<f64> = runs
                .iter()
                .filter(|r| r.case == k.name)
                .filter_map(|r| r.metric(metric))
                .collect();
            v.sort_by(f64::total_cmp);
            v
        })
        .collect();
    let finite_max = values
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0f64, f64::max);
    let x_max = (finite_max * 1.05).clamp(1.2, 20.0);
    let label_w: u32 = 430;
    let (left, right) = root.split_horizontally(label_w);
    let mut chart = ChartBuilder::on(&right)
        .margin(10)
        .x_label_area_size(40)
        .caption(label, ("sans-serif", 18))
        .build_cartesian_2d(0.0..x_max, 0.0..rows as f64)?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .disable_y_axis()
        .x_desc(label)
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(1.0, 0.0), (1.0, rows as f64)],
        BLACK.mix(0.4),
    )))?;
    for (i, (k, v)) in c.cases.iter().zip(&values).enumerate() {
        let y = rows as f64 - i as f64 - 0.5;
        let color = if k.adaptive { ADAPTIVE } else { NOMINAL };
        for (j, x) in v.iter().enumerate() {
            // A deterministic jitter spreads the dots over the row.
            let dy = ((j * 37 % 17) as f64 / 17.0 - 0.5) * 0.6;
            if x.is_finite() {
                chart.draw_series(std::iter::once(Circle::new(
                    (x.min(x_max), y + dy),
                    2,
                    color.mix(0.5).filled(),
                )))?;
            } else {
                chart.draw_series(std::iter::once(Cross::new(
                    (x_max * 0.995, y + dy),
                    3,
                    color.stroke_width(1),
                )))?;
            }
        }
        for (q, col) in [(50.0, BLACK), (90.0, ADAPTIVE), (99.0, GREY)] {
            if let Some(x) = crate::sim::montecarlo::percentile(v, q).filter(|x| x.is_finite()) {
                let x = x.min(x_max);
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, y - 0.42), (x, y + 0.42)],
                    col.stroke_width(3),
                )))?;
            }
        }
        let (_, ph) = left.dim_in_pixel();
        let plot_top = 10 + 18 + 10; // margin + caption
        let plot_h = ph as i32 - plot_top - 10 - 40;
        let py = plot_top + ((i as f64 + 0.5) / rows as f64 * plot_h as f64) as i32;
        left.draw(&Text::new(
            k.name.clone(),
            (label_w as i32 - 6, py),
            text_style(if rows > 40 { 10 } else { 13 }, HPos::Right, VPos::Center),
        ))?;
    }
    root.present()?;
    Ok(())
}

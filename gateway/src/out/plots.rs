//! PNG plots of a flight and of a sweep (plotters, bitmap backend, embedded
//! DejaVu Sans font: no system font libraries needed).
//!
//! The style of every figure: setpoints are black dashed (or dotted) lines
//! drawn under the measured lines; ground traces have equal axis scales in
//! pixels (a circle looks like a circle); legends sit in a strip above the
//! panels, never on the data; the title and subtitle say the wind and the
//! fault of the runs shown. Non-finite values break a line instead of
//! drawing it to a corner, and a run without samples draws an empty panel.

use std::error::Error;
use std::path::Path;
use std::sync::Once;

use controller::{AutopilotParams, FlightPhase, Leg, Mission};
use plant_sim::{Fault, FaultKind};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::GatewayError;
use crate::record::FlightRecord;
use crate::sim::lockstep::FlightResult;
use crate::sim::metrics::RunMetrics;
use crate::sim::sweep::SweepResults;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

pub(super) type PlotResult<T = ()> = Result<T, Box<dyn Error>>;
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

pub(super) fn register_font() {
    REGISTER.call_once(|| {
        // A failure leaves text unrendered; the plot itself still draws.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

pub(super) fn wrap<T>(path: &Path, r: PlotResult<T>) -> Result<T, GatewayError> {
    // The backend's error is not Send: its message is kept.
    r.map_err(|e| GatewayError::Plot {
        path: path.to_path_buf(),
        source: e.to_string().into(),
    })
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];
/// The nominal (fixed-gain) run's colour.
pub(super) const NOMINAL: RGBColor = COLORS[0];
/// The adaptive (RCAC) run's colour.
pub(super) const ADAPTIVE: RGBColor = COLORS[1];
/// The metric window's shading.
const BAND: RGBColor = RGBColor(236, 236, 236);
pub(super) const GREY: RGBColor = RGBColor(120, 120, 120);

/// Most points of one line: a flight's samples are thinned to this (a
/// 50 Hz record of a two-minute flight is about 6000 samples).
const MAX_POINTS: usize = 3000;

/// Panel margin and label areas (pixels): the plotting area of a panel
/// is its size less these, which [`equal_scale`] relies on.
const MARGIN: u32 = 10;
const X_LABELS: u32 = 36;
const Y_LABELS: u32 = 56;

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// The samples of a flight thinned to at most [`MAX_POINTS`] (no copy).
fn thin(s: &[FlightRecord]) -> impl Iterator<Item = &FlightRecord> + Clone {
    s.iter().step_by(s.len().div_ceil(MAX_POINTS).max(1))
}

/// A polyline cut at its non-finite points.
fn finite_runs(pts: impl Iterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for p in pts {
        if p.0.is_finite() && p.1.is_finite() {
            if let Some(last) = out.last_mut() {
                last.push(p);
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|l| !l.is_empty());
    out
}

/// How a line is drawn.
#[derive(Clone, Copy)]
enum Stroke {
    Solid(RGBColor, u32),
    Dashed(RGBColor, u32),
    Dotted(RGBColor, u32),
}

fn draw_line(c: &mut Chart, pts: impl Iterator<Item = (f64, f64)>, k: Stroke) -> PlotResult {
    for seg in finite_runs(pts) {
        match k {
            Stroke::Solid(col, w) => {
                c.draw_series(LineSeries::new(seg, col.stroke_width(w)))?;
            }
            Stroke::Dashed(col, w) => {
                c.draw_series(DashedLineSeries::new(seg, 8, 5, col.stroke_width(w)))?;
            }
            Stroke::Dotted(col, w) => {
                c.draw_series(DashedLineSeries::new(seg, 2, 4, col.stroke_width(w)))?;
            }
        }
    }
    Ok(())
}

/// A legend entry's sample.
#[derive(Clone, Copy)]
enum Key {
    Line(Stroke),
    Bar(RGBColor),
    Band,
}

pub(super) fn text_style(size: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    ("sans-serif", size)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(h, v))
}

/// The header strip of a figure: title, subtitle (one line per `\n`) and
/// the legend on rows of their own, above `root`'s panels. Returns the area left for them.
fn header<'a>(
    root: &Area<'a>,
    title: &str,
    subtitle: &str,
    keys: &[(Key, String)],
) -> PlotResult<Area<'a>> {
    let (w, _) = root.dim_in_pixel();
    let w = w as i32;
    let legend_font = text_style(15, HPos::Left, VPos::Center);
    // Legend rows: entries laid out left to right, wrapped at the width.
    let mut rows: Vec<Vec<(usize, i32)>> = vec![Vec::new()];
    let mut x = 0;
    let mut widths = Vec::with_capacity(keys.len());
    for (i, (_, label)) in keys.iter().enumerate() {
        let (tw, _) = root.estimate_text_size(label, &legend_font)?;
        let item = 40 + tw as i32 + 24;
        if x + item > w - 40 && x > 0 {
            rows.push(Vec::new());
            x = 0;
        }
        if let Some(r) = rows.last_mut() {
            r.push((i, x));
        }
        widths.push(item);
        x += item;
    }
    let sub_lines: Vec<&str> = subtitle.lines().collect();
    let subtitle_h = 22 * sub_lines.len() as i32;
    let legend_h = if keys.is_empty() {
        0
    } else {
        26 * rows.len() as i32
    };
    let height = 40 + subtitle_h + legend_h + 6;
    let (top, rest) = root.split_vertically(height);
    top.draw(&Text::new(
        title.to_string(),
        (w / 2, 8),
        text_style(24, HPos::Center, VPos::Top),
    ))?;
    for (k, line) in sub_lines.iter().enumerate() {
        top.draw(&Text::new(
            line.to_string(),
            (w / 2, 40 + 22 * k as i32),
            text_style(15, HPos::Center, VPos::Top),
        ))?;
    }
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(i, _)| widths[*i]).sum();
        let x0 = (w - total) / 2;
        let y = 40 + subtitle_h + 13 + 26 * r as i32;
        for &(i, dx) in row {
            let x = x0 + dx;
            let (key, label) = &keys[i];
            match *key {
                Key::Line(Stroke::Solid(col, sw)) => {
                    top.draw(&PathElement::new(
                        vec![(x, y), (x + 32, y)],
                        col.stroke_width(sw.max(2)),
                    ))?;
                }
                Key::Line(Stroke::Dashed(col, sw)) | Key::Line(Stroke::Dotted(col, sw)) => {
                    let (dash, gap) = if matches!(key, Key::Line(Stroke::Dashed(..))) {
                        (8, 5)
                    } else {
                        (2, 4)
                    };
                    let mut a = x;
                    while a < x + 32 {
                        let b = (a + dash).min(x + 32);
                        top.draw(&PathElement::new(
                            vec![(a, y), (b, y)],
                            col.stroke_width(sw.max(2)),
                        ))?;
                        a = b + gap;
                    }
                }
                Key::Bar(col) => {
                    top.draw(&Rectangle::new(
                        [(x + 8, y - 7), (x + 24, y + 7)],
                        col.filled(),
                    ))?;
                }
                Key::Band => {
                    top.draw(&Rectangle::new(
                        [(x, y - 8), (x + 32, y + 8)],
                        BAND.filled(),
                    ))?;
                    top.draw(&Rectangle::new([(x, y - 8), (x + 32, y + 8)], GREY))?;
                }
            }
            top.draw(&Text::new(label.clone(), (x + 40, y), legend_font.clone()))?;
        }
    }
    Ok(rest)
}

/// `area` under a title line (none for an empty title).
fn titled<'a>(area: &Area<'a>, title: &str, size: u32) -> PlotResult<Area<'a>> {
    if title.is_empty() {
        return Ok(area.clone());
    }
    Ok(area.titled(title, ("sans-serif", size))?)
}

/// The desired path of mission `m` as polylines (east, north).
fn desired_path(m: &Mission) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    for i in 0..m.len() {
        match m.leg(i) {
            Some(Leg::Takeoff { target, .. }) | Some(Leg::Waypoint { target, .. }) => {
                let a = m.leg_start(i);
                out.push(vec![(a.e, a.n), (target.e, target.n)]);
            }
            Some(Leg::Loiter { center, radius, .. }) => {
                out.push(
                    (0..=180)
                        .map(|k| {
                            let a = k as f64 / 180.0 * std::f64::consts::TAU;
                            (center.e + radius * a.sin(), center.n + radius * a.cos())
                        })
                        .collect(),
                );
            }
            Some(Leg::Land {
                approach,
                touchdown,
            }) => out.push(vec![(approach.e, approach.n), (touchdown.e, touchdown.n)]),
            None => {}
        }
    }
    out
}

/// East and north axis ranges covering both data ranges, times `margin`,
/// with one scale in metres per pixel on a plotting area of `pixels`
/// (width, height): a circle looks like a circle.
fn equal_scale(
    (e0, e1): (f64, f64),
    (n0, n1): (f64, f64),
    margin: f64,
    (w, h): (u32, u32),
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let per_px = ((e1 - e0) / w).max((n1 - n0) / h).max(1e-9) * margin;
    let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let (he, hn) = (per_px * w / 2.0, per_px * h / 2.0);
    ((ec - he)..(ec + he), (nc - hn)..(nc + hn))
}

/// The plotting area (pixels) a panel of `area`'s size gets from
/// [`chart`].
fn plot_pixels(area: &Area) -> (u32, u32) {
    let (w, h) = area.dim_in_pixel();
    (
        w.saturating_sub(2 * MARGIN + Y_LABELS),
        h.saturating_sub(2 * MARGIN + X_LABELS),
    )
}

/// A panel's chart with the house mesh (no minor grid lines).
fn chart<'a, 'b>(
    area: &'a Area<'b>,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    x_desc: &str,
    y_desc: &str,
) -> PlotResult<Chart<'a, 'b>> {
    let mut c = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(x, y)?;
    c.configure_mesh()
        .max_light_lines(0)
        .bold_line_style(BLACK.mix(0.12))
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()?;
    Ok(c)
}

/// One ground-trace panel: the desired path (black dashed, under) and the
/// traces, on equal axis scales.
fn ground_panel(
    area: &Area,
    title: &str,
    mission: &Mission,
    traces: &[(&[FlightRecord], Stroke)],
) -> PlotResult {
    let area = titled(area, title, 17)?;
    let path = desired_path(mission);
    let pts = || traces.iter().flat_map(|(s, _)| thin(s));
    let plan = || path.iter().flatten();
    let e = range(pts().map(|s| s.state().pos[1]).chain(plan().map(|p| p.0)));
    let n = range(pts().map(|s| s.state().pos[0]).chain(plan().map(|p| p.1)));
    let (x, y) = equal_scale(e, n, 1.0, plot_pixels(&area));
    let mut c = chart(&area, x, y, "east (m)", "north (m)")?;
    for seg in path {
        draw_line(&mut c, seg.into_iter(), Stroke::Dashed(BLACK, 2))?;
    }
    for (s, stroke) in traces {
        draw_line(
            &mut c,
            thin(s).map(|x| (x.state().pos[1], x.state().pos[0])),
            *stroke,
        )?;
    }
    Ok(())
}

/// What a line of a time panel shows.
#[derive(Clone, Copy)]
enum Signal {
    /// Bank Φ (deg).
    Roll,
    /// Bank setpoint Φ_s (deg).
    RollSp,
    /// Elevation Θ (deg).
    Pitch,
    /// Elevation setpoint Θ_s (deg).
    PitchSp,
    /// RCAC θ_Φ (1/s).
    ThetaRoll,
    /// Fixed k_φ (1/s).
    KRoll,
    /// RCAC θ_Θ (1/s).
    ThetaPitch,
    /// Fixed k_θ (1/s).
    KPitch,
    /// A surface's measured position (deg, bus order).
    Surface(usize),
    /// A surface's command (deg, bus order).
    SurfaceCmd(usize),
    /// A constant (drawn over the whole time axis).
    Const(f64),
}

impl Signal {
    fn at(self, x: &FlightRecord) -> f64 {
        let t = &x.telemetry;
        let at = |a: [f64; 4], i: usize| a.get(i).copied().unwrap_or(f64::NAN).to_degrees();
        match self {
            Self::Roll => x.state().roll.to_degrees(),
            Self::RollSp => t.roll_sp.to_degrees(),
            Self::Pitch => x.state().pitch.to_degrees(),
            Self::PitchSp => t.pitch_sp.to_degrees(),
            Self::ThetaRoll => t.rcac_roll.theta[0],
            Self::KRoll => t.k_roll,
            Self::ThetaPitch => t.rcac_pitch.theta[0],
            Self::KPitch => t.k_pitch,
            Self::Surface(i) => at(x.state().surfaces, i),
            Self::SurfaceCmd(i) => at(t.actuators.deflections(), i),
            Self::Const(v) => v,
        }
    }
}

/// A line of a time panel.
struct Line<'a> {
    samples: &'a [FlightRecord],
    signal: Signal,
    stroke: Stroke,
}

/// The metric window (phase cruise) of a flight: first and last time.
fn window(s: &[FlightRecord]) -> Option<(f64, f64)> {
    let mut t = s
        .iter()
        .filter(|x| x.telemetry.phase == FlightPhase::Cruise)
        .map(|x| x.t);
    let first = t.next()?;
    Some((first, t.next_back().unwrap_or(first)))
}

/// One time panel: the metric window shaded, then the lines in order
/// (setpoints first, so that the measured lines lie on top).
fn time_panel(
    area: &Area,
    title: &str,
    (t0, t1): (f64, f64),
    unit: &str,
    window: Option<(f64, f64)>,
    lines: &[Line],
) -> PlotResult {
    let area = titled(area, title, 16)?;
    let (y0, y1) = range(lines.iter().flat_map(|l| {
        let (konst, s) = match l.signal {
            Signal::Const(v) => (Some(v), &[][..]),
            _ => (None, l.samples),
        };
        thin(s).map(move |x| l.signal.at(x)).chain(konst)
    }));
    let mut c = chart(&area, t0..t1, y0..y1, "t (s)", unit)?;
    if let Some((w0, w1)) = window.filter(|(a, b)| a.is_finite() && b.is_finite()) {
        c.draw_series(std::iter::once(Rectangle::new(
            [(w0.max(t0), y0), (w1.min(t1), y1)],
            BAND.filled(),
        )))?;
    }
    for l in lines {
        match l.signal {
            Signal::Const(v) => draw_line(&mut c, [(t0, v), (t1, v)].into_iter(), l.stroke)?,
            s => draw_line(&mut c, thin(l.samples).map(|x| (x.t, s.at(x))), l.stroke)?,
        }
    }
    Ok(())
}

/// The time axis covering every flight in `flights`.
fn time_range<'a>(flights: impl Iterator<Item = &'a [FlightRecord]>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in flights {
        for x in [s.first(), s.last()].into_iter().flatten() {
            if x.t.is_finite() {
                lo = lo.min(x.t);
                hi = hi.max(x.t);
            }
        }
    }
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo, lo + 1.0)
    } else {
        (0.0, 1.0)
    }
}

/// A fault in words: `left aileron stuck at +10°`, else its spec.
fn fault_words(f: &Fault) -> String {
    let ch = f.channel.name().replace('_', " ");
    let onset = if f.at > 0.0 {
        format!(" from t = {} s", f.at)
    } else {
        String::new()
    };
    match f.kind {
        FaultKind::Stuck { value } if f.channel != plant_sim::Channel::Throttle => {
            format!(
                "{ch} stuck at {:+}°",
                (value.to_degrees() * 100.0).round() / 100.0
            ) + &onset
        }
        _ => f.to_string(),
    }
}

/// A fault spec for a bar's label: `L ail. +10°`.
fn fault_short(f: &Fault) -> String {
    let ch = match f.channel {
        plant_sim::Channel::LeftAileron => "L ail.".to_string(),
        plant_sim::Channel::RightAileron => "R ail.".to_string(),
        c => c.name().to_string(),
    };
    match f.kind {
        FaultKind::Stuck { value } if f.channel != plant_sim::Channel::Throttle => {
            format!("{ch} {:+}°", (value.to_degrees() * 100.0).round() / 100.0)
        }
        _ => f.to_string(),
    }
}

/// Distinct values, joined (one value for a uniform set).
fn distinct(vals: impl Iterator<Item = String>) -> String {
    let mut v: Vec<String> = Vec::new();
    for x in vals {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    if v.is_empty() {
        "—".into()
    } else {
        v.join("; ")
    }
}

fn mode(adaptive: bool) -> &'static str {
    if adaptive { "RCAC" } else { "nominal" }
}

// ---------------------------------------------------------------- flight

/// The subtitle of a flight's plots: the run, its wind and its fault.
fn flight_subtitle(r: &FlightResult) -> String {
    format!(
        "{} · α_d = {:.2} · seed {} · wind: {} · fault: {}",
        mode(r.spec.adaptive),
        r.spec.alpha_d,
        r.spec.seed,
        r.spec.wind,
        r.spec.fault.map_or("none".to_string(), |f| fault_words(&f))
    )
}

fn flight_ground_trace(path: &Path, r: &FlightResult) -> PlotResult {
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let color = if r.spec.adaptive { ADAPTIVE } else { NOMINAL };
    let keys = [
        (
            Key::Line(Stroke::Solid(color, 2)),
            "flown (true position)".into(),
        ),
        (Key::Line(Stroke::Dashed(BLACK, 2)), "desired path".into()),
    ];
    let rest = header(&root, "Ground trace", &flight_subtitle(r), &keys)?;
    ground_panel(
        &rest,
        "",
        &r.mission,
        &[(r.samples.as_slice(), Stroke::Solid(color, 2))],
    )?;
    root.present()?;
    Ok(())
}

/// Measured (solid) against setpoint (black dashed, under) in two or more
/// stacked panels, one per (title, measured, setpoint).
fn flight_panels(
    path: &Path,
    r: &FlightResult,
    title: &str,
    size: (u32, u32),
    panels: &[(&str, Signal, Signal)],
    setpoint: &str,
) -> PlotResult {
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let color = if r.spec.adaptive { ADAPTIVE } else { NOMINAL };
    let keys = [
        (Key::Line(Stroke::Solid(color, 2)), "measured".to_string()),
        (Key::Line(Stroke::Dashed(BLACK, 2)), setpoint.to_string()),
        (Key::Band, "metric window".to_string()),
    ];
    let rest = header(&root, title, &flight_subtitle(r), &keys)?;
    let s = r.samples.as_slice();
    let t = time_range(std::iter::once(s));
    let w = window(s);
    for (area, (name, meas, sp)) in rest.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let lines = [
            Line {
                samples: s,
                signal: *sp,
                stroke: Stroke::Dashed(BLACK, 2),
            },
            Line {
                samples: s,
                signal: *meas,
                stroke: Stroke::Solid(color, 2),
            },
        ];
        time_panel(area, name, t, "deg", w, &lines)?;
    }
    root.present()?;
    Ok(())
}

/// θ_Φ and θ_Θ (solid) against the run's fixed gains (black dashed) and
/// the nominal gains 1/τ (grey dashed), one panel per law; one row per
/// run in `runs`.
fn gains_panels(
    rest: &Area,
    runs: &[(String, &[FlightRecord], RGBColor)],
    base: &AutopilotParams,
    t: (f64, f64),
) -> PlotResult {
    let k_nom = [1.0 / base.attitude.roll_tc, 1.0 / base.attitude.pitch_tc];
    let areas = rest.split_evenly((runs.len().max(1), 2));
    for (row, (name, s, color)) in runs.iter().enumerate() {
        let w = window(s);
        for (ax, &nominal_k) in k_nom.iter().enumerate() {
            let Some(area) = areas.get(2 * row + ax) else {
                continue;
            };
            let (theta, k, law) = if ax == 0 {
                (Signal::ThetaRoll, Signal::KRoll, "bank law θ_Φ")
            } else {
                (Signal::ThetaPitch, Signal::KPitch, "elevation law θ_Θ")
            };
            let lines = [
                Line {
                    samples: s,
                    signal: Signal::Const(nominal_k),
                    stroke: Stroke::Dashed(GREY, 1),
                },
                Line {
                    samples: s,
                    signal: k,
                    stroke: Stroke::Dashed(BLACK, 2),
                },
                Line {
                    samples: s,
                    signal: theta,
                    stroke: Stroke::Solid(*color, 2),
                },
            ];
            let title = if name.is_empty() {
                law.to_string()
            } else {
                format!("{name}: {law}")
            };
            time_panel(area, &title, t, "gain (1/s)", w, &lines)?;
        }
    }
    Ok(())
}

fn gain_keys(color: RGBColor) -> Vec<(Key, String)> {
    vec![
        (Key::Line(Stroke::Solid(color, 2)), "RCAC gain θ".into()),
        (
            Key::Line(Stroke::Dashed(BLACK, 2)),
            "fixed gain k (α_d/τ)".into(),
        ),
        (
            Key::Line(Stroke::Dashed(GREY, 1)),
            "nominal fixed gain 1/τ (α_d = 1)".into(),
        ),
        (Key::Band, "metric window".into()),
    ]
}

fn flight_gains(path: &Path, r: &FlightResult, base: &AutopilotParams) -> PlotResult {
    let root = BitMapBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let color = if r.spec.adaptive { ADAPTIVE } else { NOMINAL };
    let rest = header(
        &root,
        "RCAC gains against the fixed gains",
        &flight_subtitle(r),
        &gain_keys(color),
    )?;
    let s = r.samples.as_slice();
    gains_panels(
        &rest,
        &[(String::new(), s, color)],
        base,
        time_range(std::iter::once(s)),
    )?;
    root.present()?;
    Ok(())
}

/// The four plots of one flight: `ground_trace.png`, `attitude.png`,
/// `rcac_gains.png` and `surfaces.png`, each titled with the run's wind
/// and fault.
pub fn flight_plots(
    dir: &Path,
    r: &FlightResult,
    base: &AutopilotParams,
) -> Result<(), GatewayError> {
    register_font();
    let p = dir.join("ground_trace.png");
    wrap(&p, flight_ground_trace(&p, r))?;
    let p = dir.join("attitude.png");
    wrap(
        &p,
        flight_panels(
            &p,
            r,
            "Bank and elevation against their setpoints",
            (1200, 860),
            &[
                ("Bank Φ (setpoint Φ_s)", Signal::Roll, Signal::RollSp),
                ("Elevation Θ (setpoint Θ_s)", Signal::Pitch, Signal::PitchSp),
            ],
            "setpoint",
        ),
    )?;
    let p = dir.join("rcac_gains.png");
    wrap(&p, flight_gains(&p, r, base))?;
    let p = dir.join("surfaces.png");
    let names = ["Left aileron", "Right aileron", "Elevator", "Rudder"];
    let panels: Vec<(&str, Signal, Signal)> = dbc::Surface::ALL
        .iter()
        .zip(names)
        .map(|(s, n)| (n, Signal::Surface(s.index()), Signal::SurfaceCmd(s.index())))
        .collect();
    wrap(
        &p,
        flight_panels(
            &p,
            r,
            "Surfaces: measured against commanded",
            (1200, 1100),
            &panels,
            "command",
        ),
    )
}

// ---------------------------------------------------------------- sweep

/// One figure of the sweep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepFigure {
    /// The study it belongs to (`α_d study`, `stuck-aileron study`).
    pub study: String,
    /// File name in the sweep's output directory.
    pub file: String,
    /// One line saying what it shows, its wind and its fault.
    pub caption: String,
}

/// A panel of a study: one case (α_d and fault), its nominal and its
/// adaptive run (indices into the sweep's runs).
struct Case {
    title: String,
    nominal: Option<usize>,
    adaptive: Option<usize>,
}

impl Case {
    fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.nominal.into_iter().chain(self.adaptive)
    }
}

/// The α_d study (healthy runs) or the fault study (runs with a fault).
struct Study {
    /// Prefix of its files: `alpha`, `stuck_aileron` or `fault`.
    prefix: &'static str,
    name: &'static str,
    cases: Vec<Case>,
    /// Its runs in sweep order (the bars).
    runs: Vec<usize>,
    /// Wind, fault and seed of its runs, for titles and captions.
    wind: String,
    fault: String,
    seed: String,
}

/// Groups the sweep's runs into the two studies (an empty one is left
/// out). Runs with the same α_d, fault and mode as an earlier one (other
/// seeds or winds) appear in the bars only.
fn studies(r: &SweepResults) -> Vec<Study> {
    let mut out = Vec::new();
    for faulty in [false, true] {
        let mut cases: Vec<(f64, Option<String>, Case)> = Vec::new();
        let mut runs = Vec::new();
        for (i, f) in r.flights.iter().enumerate() {
            if f.spec.fault.is_some() != faulty {
                continue;
            }
            runs.push(i);
            let fault = f.spec.fault.map(|x| x.to_string());
            let k = match cases
                .iter()
                .position(|(a, fl, _)| *a == f.spec.alpha_d && *fl == fault)
            {
                Some(k) => k,
                None => {
                    let title = match &f.spec.fault {
                        Some(x) => format!("α_d = {:.2}, {}", f.spec.alpha_d, fault_words(x)),
                        None => format!("α_d = {:.2}", f.spec.alpha_d),
                    };
                    cases.push((
                        f.spec.alpha_d,
                        fault,
                        Case {
                            title,
                            nominal: None,
                            adaptive: None,
                        },
                    ));
                    cases.len() - 1
                }
            };
            let case = &mut cases[k].2;
            let slot = if f.spec.adaptive {
                &mut case.adaptive
            } else {
                &mut case.nominal
            };
            if slot.is_none() {
                *slot = Some(i);
            }
        }
        if runs.is_empty() {
            continue;
        }
        let specs = || {
            runs.iter()
                .filter_map(|&i| r.flights.get(i))
                .map(|f| &f.spec)
        };
        let all_stuck = specs().all(|s| {
            s.fault.is_some_and(|f| {
                matches!(f.kind, FaultKind::Stuck { .. })
                    && matches!(
                        f.channel,
                        plant_sim::Channel::LeftAileron | plant_sim::Channel::RightAileron
                    )
            })
        });
        let (prefix, name) = match (faulty, all_stuck) {
            (false, _) => ("alpha", "α_d study"),
            (true, true) => ("stuck_aileron", "stuck-aileron study"),
            (true, false) => ("fault", "fault study"),
        };
        out.push(Study {
            prefix,
            name,
            wind: distinct(specs().map(|s| s.wind.to_string())),
            fault: distinct(
                specs().map(|s| s.fault.map_or("none".to_string(), |f| fault_words(&f))),
            ),
            seed: distinct(specs().map(|s| s.seed.to_string())),
            cases: cases.into_iter().map(|(_, _, c)| c).collect(),
            runs,
        });
    }
    out
}

impl Study {
    fn subtitle(&self) -> String {
        format!(
            "seed {} · wind: {} · fault: {}",
            self.seed, self.wind, self.fault
        )
    }

    /// "(α_d study; wind none; fault none)": the end of every caption.
    fn caption_tail(&self) -> String {
        format!("Wind: {}; fault: {}.", self.wind, self.fault)
    }
}

/// A case's panel title with its runs' outcome (a crash, and when).
fn case_title(c: &Case, r: &SweepResults, what: &str) -> String {
    let mut t = format!("{}{what}", c.title);
    for i in c.indices() {
        if let Some(m) = r.runs.get(i).filter(|m| m.crashed) {
            t.push_str(&format!(
                " · {} crashed at t = {:.0} s",
                mode(m.adaptive),
                m.sim_time
            ));
        }
    }
    t
}

fn samples(r: &SweepResults, i: Option<usize>) -> Option<&[FlightRecord]> {
    r.flights.get(i?).map(|f| f.samples.as_slice())
}

fn study_ground_traces(path: &Path, st: &Study, r: &SweepResults) -> PlotResult {
    // Tall panels in one row (up to five): the mission is taller than wide.
    let n = st.cases.len().max(1);
    let cols = n.min(5);
    let rows = n.div_ceil(cols);
    let root = BitMapBackend::new(
        path,
        ((cols as u32 * 380).max(900), 110 + rows as u32 * 760),
    )
    .into_drawing_area();
    root.fill(&WHITE)?;
    let keys = [
        (Key::Line(Stroke::Solid(NOMINAL, 2)), "nominal".into()),
        (Key::Line(Stroke::Solid(ADAPTIVE, 2)), "RCAC".into()),
        (Key::Line(Stroke::Dashed(BLACK, 2)), "desired path".into()),
    ];
    let rest = header(
        &root,
        &format!(
            "{}: ground traces (east/north, equal scales)",
            capitalise(st.name)
        ),
        &st.subtitle(),
        &keys,
    )?;
    let areas = rest.split_evenly((rows, cols));
    for (c, area) in st.cases.iter().zip(&areas) {
        let mut traces: Vec<(&[FlightRecord], Stroke)> = Vec::new();
        if let Some(s) = samples(r, c.nominal) {
            traces.push((s, Stroke::Solid(NOMINAL, 2)));
        }
        if let Some(s) = samples(r, c.adaptive) {
            traces.push((s, Stroke::Solid(ADAPTIVE, 2)));
        }
        let Some(mission) = c
            .indices()
            .find_map(|i| r.flights.get(i))
            .map(|f| &f.mission)
        else {
            continue;
        };
        ground_panel(area, &case_title(c, r, ""), mission, &traces)?;
    }
    root.present()?;
    Ok(())
}

/// Φ or Θ of each case's nominal and adaptive runs, setpoints under.
fn study_attitude(path: &Path, st: &Study, r: &SweepResults, pitch: bool) -> PlotResult {
    let n = st.cases.len().max(1);
    let root = BitMapBackend::new(path, (1300, 120 + n as u32 * 250)).into_drawing_area();
    root.fill(&WHITE)?;
    let (sym, word, meas, sp) = if pitch {
        ("Θ", "elevation", Signal::Pitch, Signal::PitchSp)
    } else {
        ("Φ", "bank", Signal::Roll, Signal::RollSp)
    };
    let keys = [
        (
            Key::Line(Stroke::Solid(NOMINAL, 2)),
            format!("{sym} nominal"),
        ),
        (Key::Line(Stroke::Solid(ADAPTIVE, 2)), format!("{sym} RCAC")),
        (
            Key::Line(Stroke::Dashed(BLACK, 2)),
            format!("{sym}_s nominal"),
        ),
        (Key::Line(Stroke::Dotted(BLACK, 2)), format!("{sym}_s RCAC")),
        (Key::Band, "metric window".into()),
    ];
    let rest = header(
        &root,
        &format!(
            "{}: {word} angle {sym} against its setpoint {sym}_s",
            capitalise(st.name)
        ),
        &st.subtitle(),
        &keys,
    )?;
    let t = time_range(
        st.cases
            .iter()
            .flat_map(|c| c.indices())
            .filter_map(|i| samples(r, Some(i))),
    );
    for (c, area) in st.cases.iter().zip(rest.split_evenly((n, 1)).iter()) {
        let nom = samples(r, c.nominal);
        let ada = samples(r, c.adaptive);
        let mut lines = Vec::with_capacity(4);
        for (s, stroke) in [
            (nom, Stroke::Dashed(BLACK, 2)),
            (ada, Stroke::Dotted(BLACK, 2)),
        ] {
            if let Some(s) = s {
                lines.push(Line {
                    samples: s,
                    signal: sp,
                    stroke,
                });
            }
        }
        for (s, col) in [(nom, NOMINAL), (ada, ADAPTIVE)] {
            if let Some(s) = s {
                lines.push(Line {
                    samples: s,
                    signal: meas,
                    stroke: Stroke::Solid(col, 2),
                });
            }
        }
        let w = ada.or(nom).and_then(window);
        let j = |i: Option<usize>| {
            let m: &RunMetrics = r.runs.get(i?)?;
            let v = if pitch { m.j_theta } else { m.j_phi };
            v.is_finite()
                .then(|| format!("{} {:.4}", mode(m.adaptive), v))
        };
        let js: Vec<String> = [j(c.nominal), j(c.adaptive)]
            .into_iter()
            .flatten()
            .collect();
        let what = if js.is_empty() {
            String::new()
        } else {
            format!(" · J_{sym} (rad): {}", js.join(", "))
        };
        time_panel(area, &case_title(c, r, &what), t, "deg", w, &lines)?;
    }
    root.present()?;
    Ok(())
}

fn study_gains(path: &Path, st: &Study, r: &SweepResults, base: &AutopilotParams) -> PlotResult {
    let runs: Vec<(String, &[FlightRecord], RGBColor)> = st
        .cases
        .iter()
        .filter_map(|c| {
            let s = samples(r, c.adaptive)?;
            Some((case_title(c, r, ""), s, ADAPTIVE))
        })
        .collect();
    let n = runs.len().max(1);
    let root = BitMapBackend::new(path, (1400, 120 + n as u32 * 240)).into_drawing_area();
    root.fill(&WHITE)?;
    let rest = header(
        &root,
        &format!(
            "{}: RCAC gains of the adaptive runs against the fixed gains",
            capitalise(st.name)
        ),
        &st.subtitle(),
        &gain_keys(ADAPTIVE),
    )?;
    let t = time_range(runs.iter().map(|(_, s, _)| *s));
    gains_panels(&rest, &runs, base, t)?;
    root.present()?;
    Ok(())
}

/// Bars higher than this are cut here and marked.
const BAR_CAP: f64 = 3.0;

/// One bar of width 0.25 from `x0`: its value `v` (cut at [`BAR_CAP`]
/// with a white break and an arrow) and the true value printed above it
/// ("—" for no value).
fn bar(root: &Area, c: &Chart, x0: f64, color: RGBColor, v: Option<f64>) -> PlotResult {
    let above = text_style(12, HPos::Center, VPos::Bottom);
    let xc = x0 + 0.125;
    let Some(v) = v.filter(|v| v.is_finite()) else {
        let (tx, ty) = c.backend_coord(&(xc, 0.0));
        root.draw(&Text::new("—", (tx, ty - 2), above))?;
        return Ok(());
    };
    let top = v.clamp(0.0, BAR_CAP);
    root.draw(&Rectangle::new(
        [
            c.backend_coord(&(x0, 0.0)),
            c.backend_coord(&(x0 + 0.25, top)),
        ],
        color.filled(),
    ))?;
    let (tx, mut ty) = c.backend_coord(&(xc, top));
    if v > BAR_CAP {
        // A white zigzag break under the top and an arrow on it.
        let (bx0, by) = c.backend_coord(&(x0, BAR_CAP * 0.93));
        let (bx1, _) = c.backend_coord(&(x0 + 0.25, BAR_CAP * 0.93));
        let steps = 4;
        let zig: Vec<(i32, i32)> = (0..=steps)
            .map(|s| {
                let x = bx0 + (bx1 - bx0) * s / steps;
                (x, by + if s % 2 == 0 { -4 } else { 4 })
            })
            .collect();
        root.draw(&PathElement::new(zig, WHITE.stroke_width(4)))?;
        root.draw(&TriangleMarker::new((tx, ty - 7), 6, BLACK.filled()))?;
        ty -= 14;
    }
    // On a white box: the reference line at 1 may pass behind it.
    let label = format!("{v:.2}");
    let (lw, lh) = root.estimate_text_size(&label, &above)?;
    let (lw, lh) = (lw as i32 / 2 + 2, lh as i32 + 2);
    root.draw(&Rectangle::new(
        [(tx - lw, ty - 2 - lh), (tx + lw, ty - 1)],
        WHITE.filled(),
    ))?;
    root.draw(&Text::new(label, (tx, ty - 2), above))?;
    Ok(())
}

/// The labels under run `m`'s group of bars at `x` (α_d, mode, fault)
/// and, for a crash, the word in the group. Whether to draw its bars.
fn bar_group_labels(root: &Area, c: &Chart, x: f64, m: &RunMetrics, ymax: f64) -> PlotResult<bool> {
    let below = text_style(14, HPos::Center, VPos::Top);
    let (px, py) = c.backend_coord(&(x + 0.5, 0.0));
    let fault = m
        .fault
        .as_deref()
        .and_then(|f| f.parse::<Fault>().ok())
        .map(|f| fault_short(&f))
        .unwrap_or_default();
    for (k, line) in [
        format!("α_d {:.2}", m.alpha_d),
        mode(m.adaptive).into(),
        fault,
    ]
    .into_iter()
    .enumerate()
    {
        root.draw(&Text::new(
            line,
            (px, py + 8 + 20 * k as i32),
            below.clone(),
        ))?;
    }
    if m.crashed {
        let (cx, cy) = c.backend_coord(&(x + 0.5, ymax * 0.12));
        root.draw(&Text::new(
            format!("crashed (t = {:.0} s)", m.sim_time),
            (cx, cy),
            ("sans-serif", 14)
                .into_font()
                .color(&COLORS[1])
                .pos(Pos::new(HPos::Center, VPos::Center)),
        ))?;
    }
    Ok(!m.crashed)
}

fn study_bars(path: &Path, st: &Study, r: &SweepResults) -> PlotResult {
    let runs: Vec<&RunMetrics> = st.runs.iter().filter_map(|&i| r.runs.get(i)).collect();
    let n = runs.len().max(1);
    let root =
        BitMapBackend::new(path, ((150 * n as u32 + 140).max(1100), 740)).into_drawing_area();
    root.fill(&WHITE)?;
    let names = ["J_Φ", "J_Θ", "J_traj"];
    let mut keys: Vec<(Key, String)> = names
        .iter()
        .enumerate()
        .map(|(k, s)| (Key::Bar(COLORS[k]), format!("{s} / nominal")))
        .collect();
    keys.push((
        Key::Line(Stroke::Dashed(BLACK, 1)),
        "healthy nominal = 1".into(),
    ));
    let rest = header(
        &root,
        &format!(
            "{}: normalised metrics (healthy nominal, α_d = 1, RCAC off = 1)",
            capitalise(st.name)
        ),
        &format!(
            "{}\nbars above {BAR_CAP} are cut at {BAR_CAP} (white break, ▲); the true value is printed above every bar",
            st.subtitle()
        ),
        &keys,
    )?;
    let ymax = runs
        .iter()
        .filter(|m| !m.crashed)
        .flat_map(|m| [m.j_phi_norm, m.j_theta_norm, m.j_traj_norm])
        .flatten()
        .filter(|v| v.is_finite())
        .fold(1.2f64, f64::max)
        .min(BAR_CAP)
        * 1.15;
    let rest = rest.margin(0, 0, 0, 10);
    let mut c = ChartBuilder::on(&rest)
        .margin(MARGIN)
        .x_label_area_size(76)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(0f64..n as f64, 0f64..ymax)?;
    c.configure_mesh()
        .disable_x_mesh()
        .max_light_lines(0)
        .bold_line_style(BLACK.mix(0.12))
        .x_labels(0)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .y_desc("J / J_nominal")
        .draw()?;
    c.draw_series(DashedLineSeries::new(
        [(0.0, 1.0), (n as f64, 1.0)],
        8,
        5,
        BLACK.stroke_width(1),
    ))?;
    for (i, m) in runs.iter().enumerate() {
        if !bar_group_labels(&root, &c, i as f64, m, ymax)? {
            continue;
        }
        for (k, v) in [m.j_phi_norm, m.j_theta_norm, m.j_traj_norm]
            .into_iter()
            .enumerate()
        {
            bar(&root, &c, i as f64 + 0.1 + k as f64 * 0.27, COLORS[k], v)?;
        }
    }
    root.present()?;
    Ok(())
}

/// The first letter in upper case, if it is ASCII (`α_d` stays `α_d`).
pub(crate) fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) if f.is_ascii() => f.to_ascii_uppercase().to_string() + c.as_str(),
        Some(f) => f.to_string() + c.as_str(),
        None => String::new(),
    }
}

/// The sweep's figures, one per figure of the paper, for the α_d study
/// (healthy runs) and the stuck-aileron study (runs with a fault): ground
/// traces, bank-angle and elevation-angle responses, RCAC gains against
/// the fixed gains and the normalised metric bars. Returns the figures
/// drawn, in order, with their captions ([`crate::out::report`] links
/// them from `report.md`). A study without runs draws nothing; one
/// without adaptive runs has no gain figure.
pub fn sweep_plots(
    dir: &Path,
    r: &SweepResults,
    base: &AutopilotParams,
) -> Result<Vec<SweepFigure>, GatewayError> {
    register_font();
    let mut out = Vec::new();
    for st in studies(r) {
        let mut add = |name: &str, caption: String| {
            let file = format!("{}_{name}.png", st.prefix);
            out.push(SweepFigure {
                study: st.name.to_string(),
                file: file.clone(),
                caption: format!("{} {}", caption, st.caption_tail()),
            });
            dir.join(file)
        };
        let cases = if st.prefix == "alpha" {
            "per α_d"
        } else {
            "per fault"
        };
        let p = add(
            "ground_traces",
            format!(
                "{}: ground traces of the nominal and RCAC flights {cases} against the desired path (black dashed), equal axis scales.",
                capitalise(st.name)
            ),
        );
        wrap(&p, study_ground_traces(&p, &st, r))?;
        let p = add(
            "bank",
            format!(
                "{}: bank angle Φ of the nominal and RCAC flights {cases} against their setpoints Φ_s (black dashed/dotted), metric window shaded.",
                capitalise(st.name)
            ),
        );
        wrap(&p, study_attitude(&p, &st, r, false))?;
        let p = add(
            "elevation",
            format!(
                "{}: elevation angle Θ of the nominal and RCAC flights {cases} against their setpoints Θ_s (black dashed/dotted), metric window shaded.",
                capitalise(st.name)
            ),
        );
        wrap(&p, study_attitude(&p, &st, r, true))?;
        if st.cases.iter().any(|c| c.adaptive.is_some()) {
            let p = add(
                "gains",
                format!(
                    "{}: RCAC gains θ_Φ and θ_Θ of the adaptive flights {cases} against the fixed gains k_φ, k_θ (black dashed) and the nominal 1/τ (grey dashed).",
                    capitalise(st.name)
                ),
            );
            wrap(&p, study_gains(&p, &st, r, base))?;
        }
        let p = add(
            "bars",
            format!(
                "{}: J_Φ, J_Θ and J_traj normalised by the healthy nominal flight, per run; bars above {BAR_CAP} cut and marked, true values printed, crashed runs marked.",
                capitalise(st.name)
            ),
        );
        wrap(&p, study_bars(&p, &st, r))?;
    }
    Ok(out)
}

/// The plan of a mission alone (`hil mission show`): its legs, home and
/// each leg's end, on equal axis scales.
pub fn mission_plan(path: &Path, mission: &Mission, name: &str) -> Result<(), GatewayError> {
    register_font();
    wrap(path, plan(path, mission, name))
}

fn plan(path: &Path, mission: &Mission, name: &str) -> PlotResult {
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let segs = desired_path(mission);
    let mut keys: Vec<(Key, String)> = (0..segs.len())
        .map(|i| {
            (
                Key::Line(Stroke::Solid(COLORS[i % COLORS.len()], 2)),
                format!("leg {i}"),
            )
        })
        .collect();
    keys.push((Key::Bar(BLACK), "home (catapult, ▲)".into()));
    let title = if name.is_empty() {
        "Mission plan".to_string()
    } else {
        format!("Mission plan: {name}")
    };
    let rest = header(&root, &title, "", &keys)?;
    let (e0, e1) = range(segs.iter().flatten().map(|p| p.0).chain([0.0]));
    let (n0, n1) = range(segs.iter().flatten().map(|p| p.1).chain([0.0]));
    let (x, y) = equal_scale((e0, e1), (n0, n1), 1.1, plot_pixels(&rest));
    let mut c = chart(&rest, x, y, "east of home (m)", "north of home (m)")?;
    for (i, seg) in segs.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        draw_line(&mut c, seg.iter().copied(), Stroke::Solid(col, 2))?;
        if let Some(end) = seg.last() {
            c.draw_series(std::iter::once(Circle::new(*end, 4, col.filled())))?;
        }
    }
    c.draw_series(std::iter::once(TriangleMarker::new(
        (0.0, 0.0),
        8,
        BLACK.filled(),
    )))?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chart's plotting area is what [`plot_pixels`] assumes, so
    /// [`equal_scale`] gives one metre per pixel on both axes.
    #[test]
    fn ground_axes_have_one_scale() {
        register_font();
        let mut buf = vec![0u8; 700 * 500 * 3];
        let root = BitMapBackend::with_buffer(&mut buf, (700, 500)).into_drawing_area();
        let (x, y) = equal_scale((0.0, 100.0), (0.0, 300.0), 1.0, plot_pixels(&root));
        let c = chart(&root, x.clone(), y.clone(), "e", "n").expect("chart");
        let (w, h) = c.plotting_area().dim_in_pixel();
        let (sx, sy) = ((x.end - x.start) / w as f64, (y.end - y.start) / h as f64);
        assert!((sx / sy - 1.0).abs() < 0.01, "{sx} vs {sy} m/px");
        assert!(x.start <= 0.0 && x.end >= 100.0 && y.start <= 0.0 && y.end >= 300.0);
    }

    /// A short sweep with a run without samples and a run with NaN
    /// values: every figure is drawn as a non-empty PNG, and report.md
    /// links every figure file in the directory.
    #[test]
    fn a_short_sweep_draws_every_figure_and_the_report_links_them() {
        use crate::sim::sweep::{SweepOptions, matrix, run_specs};
        let base = AutopilotParams::default();
        let specs: Vec<_> = matrix(1)
            .into_iter()
            .map(|s| crate::sim::scenario::RunSpec {
                max_time: 30.0,
                ..s
            })
            .collect();
        let opts = SweepOptions {
            jobs: 2,
            ..SweepOptions::default()
        };
        let mut r = run_specs(&base, specs, opts).expect("sweep");
        // Run 1 (α_d 1, adaptive) without samples; run 2 with NaN values.
        r.flights[1].samples.clear();
        for x in r.flights[2].samples.iter_mut().step_by(7) {
            x.telemetry.roll_sp = f64::NAN;
            x.telemetry.rcac_pitch.theta[0] = f64::NAN;
        }
        r.runs[3].j_phi_norm = Some(f64::NAN);
        r.runs[4].j_theta_norm = Some(7.5);
        let dir = std::env::temp_dir().join(format!("hil-sweep-plots-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let figures = sweep_plots(&dir, &r, &base).expect("plots");
        crate::out::report::write_sweep_report(&dir, &r, &figures).expect("report");
        let mut expected = Vec::new();
        for study in ["alpha", "stuck_aileron"] {
            for fig in ["ground_traces", "bank", "elevation", "gains", "bars"] {
                expected.push(format!("{study}_{fig}.png"));
            }
        }
        let drawn: Vec<&str> = figures.iter().map(|f| f.file.as_str()).collect();
        assert_eq!(drawn, expected);
        for f in &figures {
            assert!(
                !f.caption.is_empty() && f.caption.contains("Wind: none"),
                "{f:?}"
            );
        }
        let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
        let mut pngs = 0;
        for e in std::fs::read_dir(&dir).expect("read dir") {
            let name = e.expect("entry").file_name().to_string_lossy().into_owned();
            if !name.ends_with(".png") {
                continue;
            }
            pngs += 1;
            let bytes = std::fs::read(dir.join(&name)).expect("png");
            assert!(bytes.len() > 1000, "{name}: {} bytes", bytes.len());
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{name}");
            assert!(
                report.contains(&format!("]({name})")),
                "report.md does not link {name}"
            );
        }
        assert_eq!(pngs, expected.len());
        assert!(report.contains("| wind |") && report.contains("left_aileron:stuck:10"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn non_finite_points_break_a_line() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (f64::INFINITY, 0.0),
        ];
        let runs = finite_runs(pts.into_iter());
        assert_eq!(runs, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
        assert!(finite_runs(std::iter::empty()).is_empty());
    }
}

//! PNG plots of a flight and of a sweep (plotters, bitmap backend, embedded
//! DejaVu Sans font: no system font libraries needed).

use std::error::Error;
use std::path::Path;
use std::sync::Once;

use controller::{AutopilotParams, Leg, Mission};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::GatewayError;
use crate::record::FlightRecord;
use crate::sim::lockstep::FlightResult;
use crate::sim::sweep::SweepResults;

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

type PlotResult = Result<(), Box<dyn Error>>;

fn register_font() {
    REGISTER.call_once(|| {
        // A failure leaves text unrendered; the plot itself still draws.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

fn wrap(path: &Path, r: PlotResult) -> Result<(), GatewayError> {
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

/// East and north axis ranges on one scale (a circle looks like a
/// circle): the larger span, times `margin`, about each range's centre.
fn equal_axes(
    (e0, e1): (f64, f64),
    (n0, n1): (f64, f64),
    margin: f64,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let half = (e1 - e0).max(n1 - n0) * margin / 2.0;
    let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    ((ec - half)..(ec + half), (nc - half)..(nc + half))
}

fn ground_trace(path: &Path, mission: &Mission, traces: &[(&str, &[FlightRecord])]) -> PlotResult {
    let root = BitMapBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let pts = || traces.iter().flat_map(|(_, s)| s.iter());
    let path_pts = desired_path(mission);
    let plan = || path_pts.iter().flatten();
    let (e0, e1) = range(pts().map(|s| s.state().pos[1]).chain(plan().map(|p| p.0)));
    let (n0, n1) = range(pts().map(|s| s.state().pos[0]).chain(plan().map(|p| p.1)));
    let (x, y) = equal_axes((e0, e1), (n0, n1), 1.0);
    let mut c = ChartBuilder::on(&root)
        .caption("Ground trace (desired path dashed)", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)?;
    c.configure_mesh()
        .x_desc("east (m)")
        .y_desc("north (m)")
        .draw()?;
    for seg in path_pts.iter().cloned() {
        c.draw_series(DashedLineSeries::new(seg, 6, 4, BLACK.stroke_width(1)))?;
    }
    for (i, (name, s)) in traces.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        c.draw_series(LineSeries::new(
            s.iter().map(|x| (x.state().pos[1], x.state().pos[0])),
            col.stroke_width(2),
        ))?
        .label(*name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// One panel: measured (solid) against setpoint (dashed).
fn panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    unit: &str,
    s: &[FlightRecord],
    meas: impl Fn(&FlightRecord) -> f64,
    sp: impl Fn(&FlightRecord) -> f64,
) -> PlotResult {
    let (t0, t1) = range(s.iter().map(|x| x.t));
    let (y0, y1) = range(s.iter().flat_map(|x| [meas(x), sp(x)]));
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(t0..t1, y0..y1)?;
    c.configure_mesh().x_desc("t (s)").y_desc(unit).draw()?;
    c.draw_series(LineSeries::new(
        s.iter().map(|x| (x.t, meas(x))),
        COLORS[0].stroke_width(2),
    ))?
    .label("measured")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], COLORS[0].stroke_width(2)));
    c.draw_series(DashedLineSeries::new(
        s.iter().map(|x| (x.t, sp(x))),
        5,
        4,
        COLORS[1].stroke_width(2),
    ))?
    .label("setpoint / command")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], COLORS[1].stroke_width(2)));
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn attitude(path: &Path, s: &[FlightRecord]) -> PlotResult {
    let root = BitMapBackend::new(path, (1100, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((2, 1));
    panel(
        &areas[0],
        "Bank Φ and setpoint Φ_s",
        "deg",
        s,
        |x| x.state().roll.to_degrees(),
        |x| x.telemetry.roll_sp.to_degrees(),
    )?;
    panel(
        &areas[1],
        "Elevation Θ and setpoint Θ_s",
        "deg",
        s,
        |x| x.state().pitch.to_degrees(),
        |x| x.telemetry.pitch_sp.to_degrees(),
    )?;
    root.present()?;
    Ok(())
}

fn surfaces(path: &Path, s: &[FlightRecord]) -> PlotResult {
    let root = BitMapBackend::new(path, (1100, 1000)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((4, 1));
    let titles = [
        "Left aileron: measured vs commanded",
        "Right aileron",
        "Elevator",
        "Rudder",
    ];
    for ((area, title), surface) in areas.iter().zip(titles).zip(dbc::Surface::ALL) {
        let i = surface.index();
        panel(
            area,
            title,
            "deg",
            s,
            |x| x.state().surfaces[i].to_degrees(),
            |x| x.telemetry.actuators.deflections()[i].to_degrees(),
        )?;
    }
    root.present()?;
    Ok(())
}

fn gains(path: &Path, runs: &[(&str, &[FlightRecord])], base: &AutopilotParams) -> PlotResult {
    let root = BitMapBackend::new(path, (1100, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((2, 1));
    let k_nom = [1.0 / base.attitude.roll_tc, 1.0 / base.attitude.pitch_tc];
    for (ax, area) in areas.iter().enumerate() {
        let get = |x: &FlightRecord| {
            if ax == 0 {
                x.telemetry.rcac_roll.theta[0]
            } else {
                x.telemetry.rcac_pitch.theta[0]
            }
        };
        let fixed = |x: &FlightRecord| {
            if ax == 0 {
                x.telemetry.k_roll
            } else {
                x.telemetry.k_pitch
            }
        };
        let all = || runs.iter().flat_map(|(_, s)| s.iter());
        let (t0, t1) = range(all().map(|x| x.t));
        let (y0, y1) = range(
            all()
                .flat_map(|x| [get(x), fixed(x), get(x) + fixed(x)])
                .chain([0.0, k_nom[ax]]),
        );
        let title = if ax == 0 {
            "Bank law: RCAC θ_Φ (solid), fixed k_φ (dashed), nominal k_φ (black)"
        } else {
            "Elevation law: RCAC θ_Θ (solid), fixed k_θ (dashed), nominal k_θ (black)"
        };
        let mut c = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(t0..t1, y0..y1)?;
        c.configure_mesh()
            .x_desc("t (s)")
            .y_desc("gain (1/s)")
            .draw()?;
        c.draw_series(DashedLineSeries::new(
            [(t0, k_nom[ax]), (t1, k_nom[ax])],
            8,
            4,
            BLACK.stroke_width(1),
        ))?;
        for (i, (name, s)) in runs.iter().enumerate() {
            let col = COLORS[i % COLORS.len()];
            c.draw_series(LineSeries::new(
                s.iter().map(|x| (x.t, get(x))),
                col.stroke_width(2),
            ))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
            c.draw_series(DashedLineSeries::new(
                s.iter().map(|x| (x.t, fixed(x))),
                5,
                4,
                col.stroke_width(1),
            ))?;
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// The four plots of one flight.
pub fn flight_plots(
    dir: &Path,
    r: &FlightResult,
    base: &AutopilotParams,
) -> Result<(), GatewayError> {
    register_font();
    let s = &r.samples;
    let p = dir.join("ground_trace.png");
    wrap(
        &p,
        ground_trace(&p, &r.mission, &[(r.spec.label().as_str(), s)]),
    )?;
    let p = dir.join("attitude.png");
    wrap(&p, attitude(&p, s))?;
    let p = dir.join("rcac_gains.png");
    wrap(&p, gains(&p, &[(r.spec.label().as_str(), s)], base))?;
    let p = dir.join("surfaces.png");
    wrap(&p, surfaces(&p, s))
}

fn bars(path: &Path, r: &SweepResults) -> PlotResult {
    let root = BitMapBackend::new(path, (1300, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = r.runs.len();
    let cap = 3.0;
    let ymax = r
        .runs
        .iter()
        .flat_map(|m| [m.j_phi_norm, m.j_theta_norm, m.j_traj_norm])
        .flatten()
        .fold(1.2f64, f64::max)
        .min(cap);
    let mut c = ChartBuilder::on(&root)
        .caption(
            format!(
                "Normalised metrics (healthy nominal = 1; bars capped at {cap}, crashed runs empty)"
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(75)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..n as f64, 0f64..ymax * 1.05)?;
    c.configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .y_desc("J / J_nominal")
        .draw()?;
    // Two-line labels under each group: "α_d 0.50" / "RCAC on" (or the fault).
    for (i, m) in r.runs.iter().enumerate() {
        let (px, py) = c.backend_coord(&(i as f64 + 0.5, 0.0));
        let line2 = (if m.adaptive { "RCAC" } else { "nominal" }).to_string();
        let line3 = match &m.fault {
            Some(f) => format!("L ail. {}°", f.replace("left_aileron:stuck:", "")),
            None => String::new(),
        };
        let style = ("sans-serif", 13).into_font().color(&BLACK).pos(
            plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ),
        );
        root.draw(&Text::new(
            format!("α_d {:.2}", m.alpha_d),
            (px, py + 8),
            style.clone(),
        ))?;
        root.draw(&Text::new(line3, (px, py + 42), style.clone()))?;
        if m.crashed {
            let (cx, cy) = c.backend_coord(&(i as f64 + 0.5, 0.3));
            root.draw(&Text::new("crashed", (cx, cy), style.clone()))?;
        }
        root.draw(&Text::new(line2, (px, py + 26), style))?;
    }
    let names = ["J_Φ", "J_Θ", "J_traj"];
    for k in 0..3 {
        let col = COLORS[k];
        c.draw_series(r.runs.iter().enumerate().filter_map(|(i, m)| {
            let v = [m.j_phi_norm, m.j_theta_norm, m.j_traj_norm][k]?;
            if m.crashed {
                return None;
            }
            let x0 = i as f64 + 0.1 + k as f64 * 0.27;
            Some(Rectangle::new(
                [(x0, 0.0), (x0 + 0.25, v.min(cap))],
                col.filled(),
            ))
        }))?
        .label(names[k])
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], col.filled()));
    }
    c.draw_series(DashedLineSeries::new(
        [(0.0, 1.0), (n as f64, 1.0)],
        8,
        4,
        BLACK.stroke_width(1),
    ))?;
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The sweep's plots: metric bars, adaptive gains per α_d, ground traces.
pub fn sweep_plots(
    dir: &Path,
    r: &SweepResults,
    base: &AutopilotParams,
) -> Result<(), GatewayError> {
    register_font();
    let p = dir.join("metrics_bars.png");
    wrap(&p, bars(&p, r))?;
    let labels: Vec<String> = r.flights.iter().map(|f| f.spec.label()).collect();
    let adaptive_healthy: Vec<(&str, &[FlightRecord])> = r
        .flights
        .iter()
        .zip(&labels)
        .filter(|(f, _)| f.spec.adaptive && f.spec.fault.is_none())
        .map(|(f, l)| (l.as_str(), f.samples.as_slice()))
        .collect();
    let p = dir.join("rcac_gains.png");
    wrap(&p, gains(&p, &adaptive_healthy, base))?;
    let traces: Vec<(&str, &[FlightRecord])> = r
        .flights
        .iter()
        .zip(&labels)
        .filter(|(f, _)| f.spec.fault.is_some() || (f.spec.alpha_d == 1.0 && !f.spec.adaptive))
        .map(|(f, l)| (l.as_str(), f.samples.as_slice()))
        .collect();
    let p = dir.join("ground_traces.png");
    let Some(first) = r.flights.first() else {
        return Ok(());
    };
    wrap(&p, ground_trace(&p, &first.mission, &traces))
}

/// The plan of a mission alone (`hil mission show`): its legs, home and
/// each leg's end, on equal axis scales.
pub fn mission_plan(path: &Path, mission: &Mission, name: &str) -> Result<(), GatewayError> {
    register_font();
    wrap(path, plan(path, mission, name))
}

fn plan(path: &Path, mission: &Mission, name: &str) -> PlotResult {
    let root = BitMapBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let segs = desired_path(mission);
    let (e0, e1) = range(segs.iter().flatten().map(|p| p.0).chain([0.0]));
    let (n0, n1) = range(segs.iter().flatten().map(|p| p.1).chain([0.0]));
    let (x, y) = equal_axes((e0, e1), (n0, n1), 1.1);
    let title = if name.is_empty() {
        "Mission plan".to_string()
    } else {
        format!("Mission plan: {name}")
    };
    let mut c = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)?;
    c.configure_mesh()
        .x_desc("east of home (m)")
        .y_desc("north of home (m)")
        .draw()?;
    for (i, seg) in segs.iter().enumerate() {
        let col = COLORS[i % COLORS.len()];
        c.draw_series(LineSeries::new(seg.iter().copied(), col.stroke_width(2)))?
            .label(format!("leg {i}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        if let Some(end) = seg.last() {
            c.draw_series(std::iter::once(Circle::new(*end, 4, col.filled())))?;
        }
    }
    c.draw_series(std::iter::once(TriangleMarker::new(
        (0.0, 0.0),
        8,
        BLACK.filled(),
    )))?
    .label("home (catapult)")
    .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    root.present()?;
    Ok(())
}

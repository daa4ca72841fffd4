//! A Monte Carlo campaign file (`campaigns/*.toml`): the cases, the runs
//! per case, the random variables with their distributions, and the claims
//! to check. Every run's draws come only from (campaign seed, run index),
//! through [`Campaign::draws`]: run `i` of every case flies the same
//! seed, wind and airframe (a paired comparison), whatever `--jobs` or
//! sharding.
//!
//! ```toml
//! name = "paper"
//! seed = 1          # campaign seed
//! runs = 100        # runs per case
//!
//! [draws]           # random variables: a number, or a distribution
//! wind_speed = { uniform = [0.0, 4.0] }      # m/s
//! stuck_angle = { symmetric = [5.0, 15.0] }  # degrees, either sign
//! mass = { normal = [1.0, 0.05] }            # scale (±3σ)
//!
//! [[case]]          # lists expand to every combination
//! alpha_d = [1.0, 0.5]
//! adaptive = [false, true]
//!
//! [[claim]]
//! case = "a0.50-adaptive"
//! metric = "J_traj_norm"
//! max = 1.1         # at the 90th percentile unless `percentile` says
//! ```

use std::fmt::Write as _;

use plant_sim::{Channel, Fault, FaultKind, Uncertainty, WindConfig};
use serde::{Deserialize, Serialize};
use toml::{Table, Value};

use crate::error::GatewayError;
use crate::sim::lockstep::Exchange;
use crate::sim::scenario::RunSpec;

/// A campaign variable: its name in the file, unit, default (when neither
/// a case nor `[draws]` sets it) and the range it is validated against.
#[derive(Debug, Clone, Copy)]
pub struct Variable {
    /// Name in `[draws]`, in a case and in `runs.jsonl`.
    pub name: &'static str,
    /// Unit, for errors and the report.
    pub unit: &'static str,
    /// Value when nothing sets it.
    pub default: f64,
    /// Smallest value allowed.
    pub min: f64,
    /// Largest value allowed.
    pub max: f64,
    /// One line.
    pub what: &'static str,
}

const fn var(
    name: &'static str,
    unit: &'static str,
    default: f64,
    min: f64,
    max: f64,
    what: &'static str,
) -> Variable {
    Variable {
        name,
        unit,
        default,
        min,
        max,
        what,
    }
}

/// Every campaign variable, in `runs.jsonl` order. Turbulence is a level:
/// 0 none, 1 light, 2 moderate (written by name).
pub const VARIABLES: [Variable; 12] = [
    var("wind_speed", "m/s", 0.0, 0.0, 30.0, "steady wind speed"),
    var(
        "wind_from",
        "°",
        0.0,
        0.0,
        360.0,
        "direction the steady wind blows from",
    ),
    var(
        "turbulence",
        "",
        0.0,
        0.0,
        2.0,
        "Dryden gusts: none, light or moderate",
    ),
    var(
        "stuck_angle",
        "°",
        10.0,
        -90.0,
        90.0,
        "angle of a stuck surface (cases with a `CHANNEL:stuck` fault)",
    ),
    var(
        "fault_onset",
        "s",
        0.0,
        0.0,
        3600.0,
        "sim time of the fault",
    ),
    var(
        "mass",
        "×",
        1.0,
        0.5,
        2.0,
        "mass scale (inertias scale with it)",
    ),
    var(
        "cg",
        "chord",
        0.0,
        -0.3,
        0.3,
        "centre-of-gravity shift aft, in mean chords",
    ),
    var("c_l_alpha", "×", 1.0, 0.5, 1.5, "lift-curve slope scale"),
    var("c_m_alpha", "×", 1.0, 0.25, 2.0, "pitch stiffness scale"),
    var("c_d_0", "×", 1.0, 0.5, 3.0, "parasitic drag scale"),
    var("control", "×", 1.0, 0.25, 1.5, "control derivative scale"),
    var(
        "servo_lag",
        "×",
        1.0,
        0.1,
        10.0,
        "servo time constant and delay scale",
    ),
];

/// Number of campaign variables.
pub const N_VARS: usize = VARIABLES.len();

const TURBULENCE: usize = 2;
const TURBULENCE_LEVELS: [&str; 3] = ["none", "light", "moderate"];

fn var_index(name: &str) -> Option<usize> {
    VARIABLES.iter().position(|v| v.name == name)
}

/// A random variable's distribution.
#[derive(Debug, Clone, PartialEq)]
pub enum Dist {
    /// Always this value.
    Constant(f64),
    /// Uniform in [lo, hi].
    Uniform(f64, f64),
    /// Normal, truncated at ±3σ.
    Normal(f64, f64),
    /// Magnitude uniform in [lo, hi], sign + or − with equal odds.
    Symmetric(f64, f64),
    /// One of these, with equal odds.
    Choice(Vec<f64>),
}

impl Dist {
    /// The smallest and largest value it can draw.
    fn support(&self) -> (f64, f64) {
        match self {
            Dist::Constant(v) => (*v, *v),
            Dist::Uniform(a, b) => (*a, *b),
            Dist::Normal(m, s) => (m - 3.0 * s, m + 3.0 * s),
            Dist::Symmetric(_, b) => (-b, *b),
            Dist::Choice(v) => (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ),
        }
    }

    /// One draw from `rng`.
    fn draw(&self, rng: &mut plant_sim::rng::Rng) -> f64 {
        match self {
            Dist::Constant(v) => *v,
            Dist::Uniform(a, b) => a + (b - a) * rng.uniform(),
            Dist::Normal(m, s) => m + s * rng.normal().clamp(-3.0, 3.0),
            Dist::Symmetric(a, b) => {
                let mag = a + (b - a) * rng.uniform();
                if rng.uniform() < 0.5 { -mag } else { mag }
            }
            Dist::Choice(v) => {
                let k = ((rng.uniform() * v.len() as f64) as usize).min(v.len().saturating_sub(1));
                v.get(k).copied().unwrap_or(0.0)
            }
        }
    }

    /// In words, for the report.
    pub fn describe(&self, v: &Variable) -> String {
        let f = |x: f64| fmt_value(v, x);
        match self {
            Dist::Constant(x) => f(*x),
            Dist::Uniform(a, b) => format!("uniform in [{}, {}]", f(*a), f(*b)),
            Dist::Normal(m, s) => format!("normal, mean {}, σ {s} (±3σ)", f(*m)),
            Dist::Symmetric(a, b) => format!("±[{}, {}], either sign", f(*a), f(*b)),
            Dist::Choice(c) => {
                let items: Vec<String> = c.iter().map(|x| f(*x)).collect();
                format!("one of {}", items.join(", "))
            }
        }
    }
}

/// A value of variable `v` in words (turbulence by name).
pub fn fmt_value(v: &Variable, x: f64) -> String {
    if v.name == "turbulence" {
        TURBULENCE_LEVELS
            .get(x as usize)
            .copied()
            .unwrap_or("?")
            .to_string()
    } else {
        format!("{}", (x * 1e9).round() / 1e9 + 0.0)
    }
}

/// One run's draws: the plant seed and every variable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draws {
    /// Seed of the plant's random processes (noise, gusts).
    pub seed: u64,
    /// Variable values, in [`VARIABLES`] order.
    pub values: [f64; N_VARS],
}

impl Draws {
    /// As a JSON object: `seed`, then each variable (turbulence by name).
    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        m.insert("seed".into(), self.seed.into());
        for (v, x) in VARIABLES.iter().zip(self.values) {
            let value = if v.name == "turbulence" {
                serde_json::Value::from(fmt_value(v, x))
            } else {
                serde_json::Value::from(x)
            };
            m.insert(v.name.into(), value);
        }
        serde_json::Value::Object(m)
    }
}

/// A case's fault: a full fault spec, or a stuck surface whose angle is
/// drawn (`CHANNEL:stuck` without an angle). Its onset is the spec's
/// `@T`, or the `fault_onset` variable.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultTemplate {
    /// The fault (for a drawn angle, the value is replaced per run).
    pub fault: Fault,
    /// The angle comes from `stuck_angle`.
    pub drawn_angle: bool,
    /// The onset comes from `fault_onset`.
    pub drawn_onset: bool,
    /// As written.
    pub spec: String,
}

impl FaultTemplate {
    fn parse(spec: &str) -> Result<Self, String> {
        let (body, drawn_onset) = match spec.split_once('@') {
            Some((b, _)) => (b, false),
            None => (spec, true),
        };
        let parts: Vec<&str> = body.trim().split(':').collect();
        let drawn_angle = parts.len() == 2 && parts[1] == "stuck";
        let full = if drawn_angle {
            format!("{}:0{}", body.trim(), &spec[body.len()..])
        } else {
            spec.to_string()
        };
        let fault: Fault = full
            .parse()
            .map_err(|e: plant_sim::PlantError| e.to_string())?;
        if drawn_angle && fault.channel == Channel::Throttle {
            return Err("a stuck throttle takes its fraction in the spec".into());
        }
        Ok(Self {
            fault,
            drawn_angle,
            drawn_onset,
            spec: spec.to_string(),
        })
    }

    fn instance(&self, d: &[f64; N_VARS]) -> Fault {
        let mut f = self.fault;
        if self.drawn_angle {
            f.kind = FaultKind::Stuck {
                value: d[3].to_radians(),
            };
        }
        if self.drawn_onset {
            f.at = d[4];
        }
        f
    }
}

/// One case: the autopilot and fault flown, and the variables it fixes.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Unique name (the `case` of `runs.jsonl` and the claims).
    pub name: String,
    /// Degradation factor.
    pub alpha_d: f64,
    /// RCAC on.
    pub adaptive: bool,
    /// Fault, if any.
    pub fault: Option<FaultTemplate>,
    /// Variables this case fixes (over `[draws]`).
    pub fixed: [Option<f64>; N_VARS],
}

/// A claim checked at a percentile of a metric over the matching cases.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// In words (default: made from the rest).
    pub text: String,
    /// Case name; `*` matches any run of characters, `|` separates
    /// alternatives.
    pub case: String,
    /// A metric of [`crate::sim::montecarlo::METRICS`], or `completed`
    /// (the fraction of runs completed and landed).
    pub metric: String,
    /// Percentile (0..100) of the metric; ignored for `completed`.
    pub percentile: f64,
    /// Upper bound, if any.
    pub max: Option<f64>,
    /// Lower bound, if any.
    pub min: Option<f64>,
}

/// A campaign, validated and expanded.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The file, as given.
    pub file: String,
    /// The file's text (copied into every output directory, compared on
    /// resume and merge).
    pub text: String,
    /// Name.
    pub name: String,
    /// One paragraph.
    pub description: String,
    /// Campaign seed.
    pub seed: u64,
    /// Runs per case.
    pub runs: usize,
    /// Frames or direct calls.
    pub exchange: Exchange,
    /// Loiter time of the mission (s), if the campaign shortens it.
    pub loiter_seconds: Option<f64>,
    /// Shard count for `--shard auto` on a Kubernetes Indexed Job.
    pub shards: Option<usize>,
    /// The distributions of `[draws]`, per variable.
    pub draws: [Option<Dist>; N_VARS],
    /// The cases, expanded, in file order.
    pub cases: Vec<Case>,
    /// The claims.
    pub claims: Vec<Claim>,
}

/// The metrics a claim may name (besides `completed`).
pub const CLAIM_METRICS: [&str; 9] = [
    "J_phi",
    "J_theta",
    "J_traj",
    "J_phi_norm",
    "J_theta_norm",
    "J_traj_norm",
    "at_limit_max",
    "rate_ratio_max",
    "roughness_ratio_max",
];

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: &str, reason: impl Into<String>) -> GatewayError {
        GatewayError::Campaign {
            file: self.file.to_string(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    fn number(&self, field: &str, v: &Value) -> Result<f64, GatewayError> {
        let x = match v {
            Value::Float(f) => *f,
            Value::Integer(i) => *i as f64,
            _ => return Err(self.err(field, format!("expected a number, got `{v}`"))),
        };
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, "must be finite"))
        }
    }

    /// A variable's value: a number, or a turbulence level by name.
    fn var_value(&self, field: &str, k: usize, v: &Value) -> Result<f64, GatewayError> {
        if k == TURBULENCE {
            let s = v
                .as_str()
                .ok_or_else(|| self.err(field, "expected `none`, `light` or `moderate`"))?;
            return TURBULENCE_LEVELS
                .iter()
                .position(|l| *l == s)
                .map(|i| i as f64)
                .ok_or_else(|| {
                    self.err(
                        field,
                        format!("`{s}` is not a level: none, light or moderate"),
                    )
                });
        }
        let x = self.number(field, v)?;
        let var = &VARIABLES[k];
        if !(var.min..=var.max).contains(&x) {
            return Err(self.err(
                field,
                format!(
                    "{x} is outside {}..{} {} ({})",
                    var.min, var.max, var.unit, var.what
                ),
            ));
        }
        Ok(x)
    }

    fn pair(&self, field: &str, v: &Value) -> Result<(f64, f64), GatewayError> {
        match v.as_array().map(Vec::as_slice) {
            Some([a, b]) => Ok((
                self.number(&format!("{field}[0]"), a)?,
                self.number(&format!("{field}[1]"), b)?,
            )),
            _ => Err(self.err(field, "expected two numbers [a, b]")),
        }
    }

    fn dist(&self, field: &str, k: usize, v: &Value) -> Result<Dist, GatewayError> {
        let t = match v {
            Value::Table(t) => t,
            Value::Array(_) => {
                return Err(self.err(
                    field,
                    "a list: write { choice = [...] } to draw one of them, or list them in a [[case]] to fly each",
                ));
            }
            _ => return Ok(Dist::Constant(self.var_value(field, k, v)?)),
        };
        let mut keys = t.keys();
        let (Some(kind), None) = (keys.next(), keys.next()) else {
            return Err(self.err(
                field,
                "expected one of { uniform = [a, b] }, { normal = [mean, sd] }, { symmetric = [a, b] }, { choice = [...] }",
            ));
        };
        let f = format!("{field}.{kind}");
        let arg = &t[kind];
        let d = match kind.as_str() {
            "uniform" => {
                let (a, b) = self.pair(&f, arg)?;
                if a > b {
                    return Err(self.err(&f, format!("lower bound {a} above upper bound {b}")));
                }
                Dist::Uniform(a, b)
            }
            "normal" => {
                let (m, s) = self.pair(&f, arg)?;
                if s < 0.0 {
                    return Err(self.err(&f, format!("standard deviation {s} is negative")));
                }
                Dist::Normal(m, s)
            }
            "symmetric" => {
                let (a, b) = self.pair(&f, arg)?;
                if !(0.0 <= a && a <= b) {
                    return Err(self.err(&f, format!("needs 0 ≤ a ≤ b, got [{a}, {b}]")));
                }
                Dist::Symmetric(a, b)
            }
            "choice" => {
                let items = arg
                    .as_array()
                    .filter(|a| !a.is_empty())
                    .ok_or_else(|| self.err(&f, "expected a non-empty list"))?;
                let mut c = Vec::with_capacity(items.len());
                for (i, x) in items.iter().enumerate() {
                    c.push(self.var_value(&format!("{f}[{i}]"), k, x)?);
                }
                Dist::Choice(c)
            }
            other => {
                return Err(self.err(
                    field,
                    format!("unknown distribution `{other}`: uniform, normal, symmetric or choice"),
                ));
            }
        };
        if k == TURBULENCE && !matches!(d, Dist::Choice(_) | Dist::Constant(_)) {
            return Err(self.err(field, "turbulence is a level: a name or { choice = [...] }"));
        }
        let (lo, hi) = d.support();
        let var = &VARIABLES[k];
        if lo < var.min || hi > var.max {
            return Err(self.err(
                field,
                format!(
                    "draws reach {lo}..{hi} {}, outside {}..{} ({})",
                    var.unit, var.min, var.max, var.what
                ),
            ));
        }
        Ok(d)
    }

    /// A scalar or a list, as a list.
    fn list<'v>(&self, v: &'v Value) -> Vec<&'v Value> {
        match v {
            Value::Array(a) => a.iter().collect(),
            other => vec![other],
        }
    }
}

fn get_u64(c: &Ctx, t: &Table, key: &str, default: Option<u64>) -> Result<u64, GatewayError> {
    match t.get(key) {
        Some(Value::Integer(i)) if *i >= 0 => Ok(*i as u64),
        Some(v) if key == "runs" => {
            Err(c.err(key, format!("expected 1..1000000 runs per case, got `{v}`")))
        }
        Some(v) => Err(c.err(key, format!("expected a non-negative integer, got `{v}`"))),
        None => default.ok_or_else(|| c.err(key, "missing")),
    }
}

impl Campaign {
    /// Reads and validates a campaign file.
    pub fn load(path: &std::path::Path) -> Result<Self, GatewayError> {
        let text = std::fs::read_to_string(path).map_err(|e| GatewayError::Io {
            path: path.to_path_buf(),
            what: "cannot read the campaign file",
            source: e,
        })?;
        Self::parse(&path.display().to_string(), &text)
    }

    /// Validates a campaign's text (`file` names it in errors).
    pub fn parse(file: &str, text: &str) -> Result<Self, GatewayError> {
        let c = Ctx { file };
        let t: Table = text
            .parse()
            .map_err(|e: toml::de::Error| c.err("", e.to_string()))?;
        const KEYS: [&str; 10] = [
            "name",
            "description",
            "seed",
            "runs",
            "exchange",
            "loiter_seconds",
            "shards",
            "draws",
            "case",
            "claim",
        ];
        if t.contains_key("max_time") {
            return Err(c.err(
                "max_time",
                "the time limit comes from the mission (its legs at cruise speed)",
            ));
        }
        if let Some(k) = t.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(c.err(
                k,
                format!("unknown key; expected one of {}", KEYS.join(", ")),
            ));
        }
        let name = match t.get("name") {
            Some(Value::String(s)) if !s.trim().is_empty() => s.clone(),
            Some(_) => return Err(c.err("name", "expected a non-empty string")),
            None => return Err(c.err("name", "missing")),
        };
        let description = match t.get("description") {
            Some(Value::String(s)) => s.clone(),
            Some(_) => return Err(c.err("description", "expected a string")),
            None => String::new(),
        };
        let seed = get_u64(&c, &t, "seed", Some(1))?;
        let runs = get_u64(&c, &t, "runs", None)? as usize;
        if !(1..=1_000_000).contains(&runs) {
            return Err(c.err("runs", format!("{runs} runs per case: expected 1..1000000")));
        }
        let exchange = match t.get("exchange").map(Value::as_str) {
            None | Some(Some("frames")) => Exchange::Frames,
            Some(Some("direct")) => Exchange::Direct,
            Some(_) => return Err(c.err("exchange", "expected `frames` or `direct`")),
        };
        let loiter_seconds = match t.get("loiter_seconds") {
            Some(v) => {
                let x = c.number("loiter_seconds", v)?;
                if !(0.0..=3600.0).contains(&x) {
                    return Err(c.err("loiter_seconds", "expected 0..3600 s"));
                }
                Some(x)
            }
            None => None,
        };
        let shards = match t.get("shards") {
            Some(_) => {
                let n = get_u64(&c, &t, "shards", None)? as usize;
                if n == 0 {
                    return Err(c.err("shards", "at least 1"));
                }
                Some(n)
            }
            None => None,
        };
        let draws = parse_draws(&c, t.get("draws"))?;
        let cases = parse_cases(&c, t.get("case"))?;
        let claims = parse_claims(&c, t.get("claim"), &cases)?;
        let campaign = Self {
            file: file.to_string(),
            text: text.to_string(),
            name,
            description,
            seed,
            runs,
            exchange,
            loiter_seconds,
            shards,
            draws,
            cases,
            claims,
        };
        campaign.check_extremes(&c)?;
        Ok(campaign)
    }

    /// Every plant at the corners of the airframe draws must build: a
    /// long servo lag beyond what the servo model holds is refused here,
    /// not in the middle of a campaign.
    fn check_extremes(&self, c: &Ctx) -> Result<(), GatewayError> {
        for k in 5..N_VARS {
            let mut values: Vec<f64> = vec![VARIABLES[k].default];
            if let Some(d) = &self.draws[k] {
                let (lo, hi) = d.support();
                values = vec![lo, hi];
            }
            for case in &self.cases {
                if let Some(x) = case.fixed[k] {
                    values.push(x);
                }
            }
            for x in values {
                let mut d = self.defaults();
                d[k] = x;
                let spec = self.spec_of(&self.cases[0], &Draws { seed: 1, values: d });
                spec.uncertainty
                    .validate()
                    .and_then(|()| spec.plant_config().validate())
                    .map_err(|e| {
                        c.err(
                            &format!("draws.{}", VARIABLES[k].name),
                            format!("at {x}: {e}"),
                        )
                    })?;
            }
        }
        Ok(())
    }

    fn defaults(&self) -> [f64; N_VARS] {
        let mut d = [0.0; N_VARS];
        for (i, v) in VARIABLES.iter().enumerate() {
            d[i] = v.default;
        }
        d
    }

    /// Run `index`'s draws: the plant seed and each variable from its own
    /// stream of (campaign seed, run index, variable), so adding a
    /// variable to a campaign leaves the others' draws as they were.
    pub fn draws(&self, index: usize) -> Draws {
        let stream = |k: u64| {
            plant_sim::rng::Rng::new(mix(
                mix(mix(self.seed) ^ index as u64) ^ k.wrapping_mul(0xA24B_AED4_963E_E407)
            ))
        };
        // A seed JSON readers hold exactly (53 bits).
        let seed = stream(0).next_u64() >> 11;
        let mut values = self.defaults();
        for (k, d) in self.draws.iter().enumerate() {
            if let Some(d) = d {
                values[k] = d.draw(&mut stream(k as u64 + 1));
            }
        }
        Draws { seed, values }
    }

    /// The draws of run `index` as case `case` flies them (its fixed
    /// variables over the campaign's).
    pub fn case_draws(&self, case: &Case, index: usize) -> Draws {
        let mut d = self.draws(index);
        for (k, f) in case.fixed.iter().enumerate() {
            if let Some(x) = f {
                d.values[k] = *x;
            }
        }
        d
    }

    /// The flight of `case` with draws `d` (its time limit still to be
    /// set from the mission).
    pub fn spec_of(&self, case: &Case, d: &Draws) -> RunSpec {
        let v = &d.values;
        let mut wind = WindConfig::calm();
        let to = (v[1] + 180.0).to_radians();
        wind.steady_ned = [v[0] * to.cos(), v[0] * to.sin(), 0.0];
        wind.gusts = match v[TURBULENCE] as usize {
            1 => Some(plant_sim::wind::Dryden::light(22.0)),
            2 => Some(plant_sim::wind::Dryden::moderate(22.0)),
            _ => None,
        };
        RunSpec {
            alpha_d: case.alpha_d,
            adaptive: case.adaptive,
            fault: case.fault.as_ref().map(|f| f.instance(v)),
            wind,
            seed: d.seed,
            uncertainty: Uncertainty {
                mass: v[5],
                cg: v[6],
                c_l_alpha: v[7],
                c_m_alpha: v[8],
                c_d_0: v[9],
                control: v[10],
                servo_lag: v[11],
            },
            max_time: 400.0,
        }
    }

    /// What the runs depend on in the campaign: its seed, exchange,
    /// mission change, distributions and cases (not its name, description,
    /// run count or claims). A directory resumes, and shards merge, only
    /// under the same key; more runs per case extend a campaign.
    pub fn flight_key(&self) -> String {
        format!(
            "{:?}",
            (
                self.seed,
                self.exchange,
                self.loiter_seconds,
                &self.draws,
                &self.cases
            )
        )
    }

    /// The latest a fault of any case can strike (s), if a case has one.
    pub fn latest_fault_onset(&self) -> Option<f64> {
        let drawn = match &self.draws[4] {
            Some(d) => d.support().1,
            None => VARIABLES[4].default,
        };
        self.cases
            .iter()
            .filter_map(|k| {
                let f = k.fault.as_ref()?;
                Some(if f.drawn_onset {
                    k.fixed[4].unwrap_or(drawn)
                } else {
                    f.fault.at
                })
            })
            .reduce(f64::max)
    }

    /// Runs in all (cases × runs per case).
    pub fn total_runs(&self) -> usize {
        self.cases.len() * self.runs
    }

    /// The random variables in words, for the report.
    pub fn describe_draws(&self) -> String {
        let mut s = String::new();
        for (v, d) in VARIABLES.iter().zip(&self.draws) {
            if let Some(d) = d {
                let _ = writeln!(
                    s,
                    "- `{}` ({}{}): {}",
                    v.name,
                    v.what,
                    if v.unit.is_empty() {
                        String::new()
                    } else {
                        format!(", {}", v.unit)
                    },
                    d.describe(v)
                );
            }
        }
        s
    }
}

/// splitmix64's finaliser: one well-mixed u64 from another.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn parse_draws(c: &Ctx, v: Option<&Value>) -> Result<[Option<Dist>; N_VARS], GatewayError> {
    let mut draws: [Option<Dist>; N_VARS] = Default::default();
    let Some(v) = v else { return Ok(draws) };
    let t = v
        .as_table()
        .ok_or_else(|| c.err("draws", "expected a table of variables"))?;
    for (k, v) in t {
        let field = format!("draws.{k}");
        let i = var_index(k).ok_or_else(|| {
            let names: Vec<&str> = VARIABLES.iter().map(|v| v.name).collect();
            c.err(
                &field,
                format!("unknown variable; expected one of {}", names.join(", ")),
            )
        })?;
        draws[i] = Some(c.dist(&field, i, v)?);
    }
    Ok(draws)
}

fn parse_cases(c: &Ctx, v: Option<&Value>) -> Result<Vec<Case>, GatewayError> {
    let list = match v {
        Some(Value::Array(a)) if !a.is_empty() => a,
        Some(_) => return Err(c.err("case", "expected [[case]] tables")),
        None => return Err(c.err("case", "a campaign needs at least one [[case]]")),
    };
    let mut cases: Vec<Case> = Vec::new();
    for (n, v) in list.iter().enumerate() {
        let at = format!("case[{n}]");
        let t = v.as_table().ok_or_else(|| c.err(&at, "expected a table"))?;
        for case in expand_case(c, &at, t)? {
            if cases.iter().any(|o| o.name == case.name) {
                return Err(c.err(&at, format!("two cases named `{}`", case.name)));
            }
            // Calm air has no direction: cases that differ only there are one.
            if cases.iter().any(|o| same_flight(o, &case)) {
                continue;
            }
            cases.push(case);
        }
    }
    Ok(cases)
}

/// Two cases fly the same (wind direction does not matter in calm air).
fn same_flight(a: &Case, b: &Case) -> bool {
    let norm = |c: &Case| {
        let mut f = c.fixed;
        if f[0] == Some(0.0) {
            f[1] = None;
        }
        f
    };
    a.alpha_d == b.alpha_d && a.adaptive == b.adaptive && a.fault == b.fault && norm(a) == norm(b)
}

/// A case's α_d, adaptive and fault lists.
#[allow(clippy::type_complexity)]
fn case_lists(
    c: &Ctx,
    at: &str,
    t: &Table,
) -> Result<(Vec<f64>, Vec<bool>, Vec<Option<FaultTemplate>>), GatewayError> {
    let mut alphas = Vec::new();
    for (i, v) in c
        .list(t.get("alpha_d").unwrap_or(&Value::Float(1.0)))
        .iter()
        .enumerate()
    {
        let f = format!("{at}.alpha_d[{i}]");
        let a = c.number(&f, v)?;
        if !(0.0..=1.0).contains(&a) {
            return Err(c.err(
                &f,
                format!("α_d {a} outside 0..1 (1 nominal, 0 cold start)"),
            ));
        }
        alphas.push(a);
    }
    let mut modes = Vec::new();
    for (i, v) in c
        .list(t.get("adaptive").unwrap_or(&Value::Boolean(false)))
        .iter()
        .enumerate()
    {
        modes.push(
            v.as_bool()
                .ok_or_else(|| c.err(&format!("{at}.adaptive[{i}]"), "expected true or false"))?,
        );
    }
    let mut faults = Vec::new();
    for (i, v) in c
        .list(t.get("fault").unwrap_or(&Value::String("none".into())))
        .iter()
        .enumerate()
    {
        let f = format!("{at}.fault[{i}]");
        let s = v
            .as_str()
            .ok_or_else(|| c.err(&f, "expected a fault spec"))?;
        faults.push(if s == "none" {
            None
        } else {
            Some(FaultTemplate::parse(s).map_err(|r| c.err(&f, r))?)
        });
    }
    Ok((alphas, modes, faults))
}

fn expand_case(c: &Ctx, at: &str, t: &Table) -> Result<Vec<Case>, GatewayError> {
    let prefix = match t.get("name") {
        Some(Value::String(s)) if s.contains(['|', '*']) => {
            return Err(c.err(
                &format!("{at}.name"),
                "`|` and `*` are the claims' pattern characters",
            ));
        }
        Some(Value::String(s)) if !s.trim().is_empty() => Some(s.trim().to_string()),
        Some(_) => return Err(c.err(&format!("{at}.name"), "expected a non-empty string")),
        None => None,
    };
    let (alphas, modes, faults) = case_lists(c, at, t)?;
    // Variables fixed by the case, in file order.
    let mut fixed: Vec<(usize, Vec<f64>)> = Vec::new();
    for (k, v) in t {
        if ["name", "alpha_d", "adaptive", "fault"].contains(&k.as_str()) {
            continue;
        }
        let i = var_index(k).ok_or_else(|| {
            c.err(
                &format!("{at}.{k}"),
                "unknown key; expected name, alpha_d, adaptive, fault or a variable",
            )
        })?;
        let mut xs = Vec::new();
        for (j, x) in c.list(v).iter().enumerate() {
            xs.push(c.var_value(&format!("{at}.{k}[{j}]"), i, x)?);
        }
        if xs.is_empty() {
            return Err(c.err(&format!("{at}.{k}"), "an empty list"));
        }
        fixed.push((i, xs));
    }
    for (what, empty) in [
        ("alpha_d", alphas.is_empty()),
        ("adaptive", modes.is_empty()),
        ("fault", faults.is_empty()),
    ] {
        if empty {
            return Err(c.err(&format!("{at}.{what}"), "an empty list"));
        }
    }
    let mut out = Vec::new();
    let mut combos: Vec<Vec<(usize, f64)>> = vec![Vec::new()];
    for (i, xs) in &fixed {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                xs.iter().map(move |x| {
                    let mut c = c.clone();
                    c.push((*i, *x));
                    c
                })
            })
            .collect();
    }
    if alphas.len() * modes.len() * faults.len() * combos.len() > 100_000 {
        return Err(c.err(at, "expands to more than 100000 cases"));
    }
    for fault in &faults {
        for &alpha_d in &alphas {
            for &adaptive in &modes {
                for combo in &combos {
                    let mut f = [None; N_VARS];
                    let mut label = format!(
                        "a{alpha_d:.2}-{}",
                        if adaptive { "adaptive" } else { "nominal" }
                    );
                    if let Some(ft) = fault {
                        label.push('-');
                        label.push_str(&ft.spec);
                    }
                    for &(i, x) in combo {
                        f[i] = Some(x);
                        let _ = write!(
                            label,
                            "-{}={}",
                            VARIABLES[i].name,
                            fmt_value(&VARIABLES[i], x)
                        );
                    }
                    out.push(Case {
                        name: match &prefix {
                            Some(p) => format!("{p}/{label}"),
                            None => label,
                        },
                        alpha_d,
                        adaptive,
                        fault: fault.clone(),
                        fixed: f,
                    });
                }
            }
        }
    }
    Ok(out)
}

/// Whether `name` matches `pattern`: `*` is any run of characters, `|`
/// separates alternatives.
pub fn matches(pattern: &str, name: &str) -> bool {
    pattern.split('|').any(|p| matches_one(p.trim(), name))
}

fn matches_one(pattern: &str, name: &str) -> bool {
    let parts: Vec<&str> = pattern.split('*').collect();
    if parts.len() == 1 {
        return pattern == name;
    }
    let mut rest = name;
    for (i, p) in parts.iter().enumerate() {
        if i == 0 {
            match rest.strip_prefix(p) {
                Some(r) => rest = r,
                None => return false,
            }
        } else if i == parts.len() - 1 {
            return rest.ends_with(p);
        } else {
            match rest.find(p) {
                Some(k) => rest = &rest[k + p.len()..],
                None => return false,
            }
        }
    }
    true
}

fn parse_claims(c: &Ctx, v: Option<&Value>, cases: &[Case]) -> Result<Vec<Claim>, GatewayError> {
    let list = match v {
        None => return Ok(Vec::new()),
        Some(Value::Array(a)) => a,
        Some(_) => return Err(c.err("claim", "expected [[claim]] tables")),
    };
    let mut claims = Vec::new();
    for (n, v) in list.iter().enumerate() {
        let at = format!("claim[{n}]");
        let t = v.as_table().ok_or_else(|| c.err(&at, "expected a table"))?;
        if let Some(k) = t
            .keys()
            .find(|k| !["text", "case", "metric", "percentile", "max", "min"].contains(&k.as_str()))
        {
            return Err(c.err(
                &format!("{at}.{k}"),
                "unknown key; expected text, case, metric, percentile, max, min",
            ));
        }
        let s = |k: &str| t.get(k).and_then(Value::as_str).map(str::to_string);
        let case = s("case")
            .ok_or_else(|| c.err(&format!("{at}.case"), "missing (a case name, `*` allowed)"))?;
        if let Some(alt) = case
            .split('|')
            .find(|alt| !cases.iter().any(|x| matches_one(alt.trim(), &x.name)))
        {
            return Err(c.err(
                &format!("{at}.case"),
                format!("`{}` matches no case", alt.trim()),
            ));
        }
        let metric = s("metric").ok_or_else(|| c.err(&format!("{at}.metric"), "missing"))?;
        if metric != "completed" && !CLAIM_METRICS.contains(&metric.as_str()) {
            return Err(c.err(
                &format!("{at}.metric"),
                format!(
                    "unknown metric `{metric}`; expected completed, {}",
                    CLAIM_METRICS.join(", ")
                ),
            ));
        }
        let percentile = match t.get("percentile") {
            Some(v) => c.number(&format!("{at}.percentile"), v)?,
            None => 90.0,
        };
        if !(0.0..=100.0).contains(&percentile) {
            return Err(c.err(&format!("{at}.percentile"), "expected 0..100"));
        }
        let bound = |k: &str| {
            t.get(k)
                .map(|v| c.number(&format!("{at}.{k}"), v))
                .transpose()
        };
        let (max, min) = (bound("max")?, bound("min")?);
        if max.is_none() && min.is_none() {
            return Err(c.err(&at, "a claim needs `max` or `min`"));
        }
        if metric == "completed" {
            if t.contains_key("percentile") {
                return Err(c.err(
                    &format!("{at}.percentile"),
                    "`completed` is a fraction of the runs, not a percentile of a metric",
                ));
            }
            if let Some(x) = [min, max]
                .into_iter()
                .flatten()
                .find(|x| !(0.0..=1.0).contains(x))
            {
                return Err(c.err(
                    &at,
                    format!("`completed` is a fraction 0..1 (0.99 for 99 %), got {x}"),
                ));
            }
        }
        let text = s("text").unwrap_or_else(|| {
            let mut b = String::new();
            if let Some(x) = min {
                let _ = write!(b, "≥ {x}");
            }
            if let Some(x) = max {
                let _ = write!(b, "{}≤ {x}", if b.is_empty() { "" } else { ", " });
            }
            if metric == "completed" {
                format!("{case}: completed {b}")
            } else {
                format!("{case}: p{percentile} of {metric} {b}")
            }
        });
        claims.push(Claim {
            text,
            case,
            metric,
            percentile,
            max,
            min,
        });
    }
    Ok(claims)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
name = "t"
seed = 7
runs = 4
[draws]
wind_speed = { uniform = [0.0, 4.0] }
wind_from = { uniform = [0.0, 360.0] }
stuck_angle = { symmetric = [5.0, 15.0] }
mass = { normal = [1.0, 0.05] }
[[case]]
alpha_d = [1.0, 0.5]
adaptive = [false, true]
[[case]]
fault = "left_aileron:stuck"
adaptive = true
[[claim]]
case = "a0.50-adaptive"
metric = "J_traj_norm"
max = 1.1
"#;

    fn parse(s: &str) -> Result<Campaign, String> {
        Campaign::parse("t.toml", s).map_err(|e| e.to_string())
    }

    #[test]
    fn cases_expand_and_draws_depend_only_on_seed_and_index() {
        let c = parse(SMALL).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.cases.len(), 5);
        assert_eq!(c.cases[3].name, "a0.50-adaptive");
        assert_eq!(c.draws(3), c.draws(3));
        assert_ne!(c.draws(3), c.draws(4));
        // Another case list, same seed: the same draws.
        let other = parse(
            &SMALL
                .replace("alpha_d = [1.0, 0.5]", "alpha_d = [0.25]")
                .replace("a0.50-adaptive", "a0.25-adaptive"),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(other.draws(2), c.draws(2));
        for i in 0..200 {
            let d = c.draws(i);
            let s = d.values[3].abs();
            assert!((5.0..=15.0).contains(&s), "{s}");
            assert!((0.85..=1.15).contains(&d.values[5]));
        }
        let spec = c.spec_of(&c.cases[4], &c.case_draws(&c.cases[4], 0));
        assert!(matches!(
            spec.fault.map(|f| f.kind),
            Some(FaultKind::Stuck { .. })
        ));
    }

    #[test]
    fn bad_fields_are_named() {
        for (edit, field) in [
            (("runs = 4", "runs = 0"), "runs"),
            (("[1.0, 0.05]", "[1.0, -0.05]"), "draws.mass.normal"),
            (("[1.0, 0.05]", "[1.0, 0.5]"), "draws.mass"),
            (("wind_speed", "wind_sped"), "draws.wind_sped"),
            (
                ("\"left_aileron:stuck\"", "\"left_wing:stuck\""),
                "case[1].fault[0]",
            ),
            (("\"J_traj_norm\"", "\"J_trj\""), "claim[0].metric"),
            (
                ("case = \"a0.50-adaptive\"", "case = \"nope\""),
                "claim[0].case",
            ),
        ] {
            let e = parse(&SMALL.replace(edit.0, edit.1))
                .err()
                .unwrap_or_default();
            assert!(e.contains(field), "{edit:?}: {e}");
        }
    }

    #[test]
    fn calm_air_directions_collapse_into_one_case() {
        let c =
            parse("name = \"e\"\nruns = 1\n[[case]]\nwind_speed = [0, 4]\nwind_from = [0, 90]\n")
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            c.cases.len(),
            3,
            "{:?}",
            c.cases.iter().map(|c| &c.name).collect::<Vec<_>>()
        );
    }

    /// The shipped campaigns load, with the cases the README promises.
    #[test]
    fn the_shipped_campaigns_are_valid() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../campaigns");
        for (file, cases, runs) in [("paper.toml", 12, 100), ("robustness.toml", 102, 100)] {
            let c = Campaign::load(&dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((c.cases.len(), c.runs), (cases, runs), "{file}");
            assert!(!c.claims.is_empty(), "{file}");
        }
    }

    #[test]
    fn patterns_match_names() {
        assert!(matches("a*-adaptive", "a0.50-adaptive"));
        assert!(matches(
            "*moderate*",
            "env/a1.00-nominal-turbulence=moderate-wind_speed=8"
        ));
        assert!(!matches("a*-nominal", "a0.50-adaptive"));
        assert!(matches("x", "x"));
        assert!(matches("a|b", "b") && !matches("a|b", "c"));
    }
}

//! The plant: airframe, servos, ESC, wind, sensors, catapult and ground,
//! advanced in fixed physics steps. Pure and seeded: the same
//! configuration and command sequence give the same trajectory.

use serde::{Deserialize, Serialize};

use crate::aerodynamics::{AeroConstants, Surfaces};
use crate::airframe::Airframe;
use crate::battery::{Battery, BatteryParams};
use crate::error::{PlantError, check};
use crate::faults::{ActiveFaults, Channel, Fault, FaultKind};
use crate::rigid_body::{
    Gammas, NX, StateVec, WindInput, derivative, euler, loads, loads_with_prop, mul,
    quat_from_euler, rk4, rotation,
};
use crate::rng::Rng;
use crate::sensors::{SensorOutputs, SensorParams, SensorTruth, Sensors};
use crate::servo::{Servo, ServoFeedback, ServoParams};
use crate::wind::{Wind, WindConfig};

/// Most faults a plant can schedule.
pub const MAX_FAULTS: usize = 8;

/// Surface and throttle commands (rad, TE down positive; throttle 0..1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SurfaceCommands {
    /// Left aileron.
    pub left_aileron: f64,
    /// Right aileron.
    pub right_aileron: f64,
    /// Elevator.
    pub elevator: f64,
    /// Rudder.
    pub rudder: f64,
    /// Throttle.
    pub throttle: f64,
}

/// Catapult launch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaunchParams {
    /// Catapult force along the rail (N).
    pub force: f64,
    /// Stroke duration (s).
    pub duration: f64,
    /// Rail elevation (rad).
    pub rail_pitch: f64,
    /// Launch heading (rad).
    pub heading: f64,
    /// Height of the rail's start above the field (m).
    pub height: f64,
}

impl Default for LaunchParams {
    fn default() -> Self {
        Self {
            force: 400.0,
            duration: 0.5,
            rail_pitch: 10f64.to_radians(),
            heading: 0.0,
            height: 1.0,
        }
    }
}

/// Ground contact and crash limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundParams {
    /// Sliding friction coefficient (belly/skid landing).
    pub friction: f64,
    /// Largest sink rate at touch-down that is not a crash (m/s).
    pub max_sink_rate: f64,
    /// Largest |bank| at touch-down (rad).
    pub max_bank: f64,
    /// Most nose-down pitch at touch-down (rad).
    pub min_pitch: f64,
}

impl Default for GroundParams {
    fn default() -> Self {
        Self {
            friction: 0.3,
            max_sink_rate: 3.0,
            max_bank: 30f64.to_radians(),
            min_pitch: (-10f64).to_radians(),
        }
    }
}

/// Everything that defines a plant run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantConfig {
    /// The airframe.
    pub airframe: Airframe,
    /// Physics rate (Hz), default 1 kHz.
    pub physics_hz: f64,
    /// Servo parameters (left aileron, right aileron, elevator, rudder).
    pub servos: [ServoParams; 4],
    /// ESC / motor time constant (s).
    pub esc_tau: f64,
    /// Sensors.
    pub sensors: SensorParams,
    /// Wind.
    pub wind: WindConfig,
    /// Faults (at most [`MAX_FAULTS`]).
    pub faults: Vec<Fault>,
    /// Seed of every random process.
    pub seed: u64,
    /// Catapult.
    pub launch: LaunchParams,
    /// Ground.
    pub ground: GroundParams,
    /// Servo command timeout (s of sim time): STANDBY when exceeded.
    pub command_timeout: f64,
    /// The flight battery (a configuration without one has the default
    /// pack).
    #[serde(default)]
    pub battery: BatteryParams,
}

impl PlantConfig {
    /// The Aerosonde with default servos, sensors, calm air and no faults.
    pub fn aerosonde(seed: u64) -> Self {
        Self {
            airframe: Airframe::aerosonde(),
            physics_hz: 1000.0,
            servos: [ServoParams::default(); 4],
            esc_tau: 0.05,
            sensors: SensorParams::default(),
            wind: WindConfig::calm(),
            faults: Vec::new(),
            seed,
            launch: LaunchParams::default(),
            ground: GroundParams::default(),
            command_timeout: 0.5,
            battery: BatteryParams::default(),
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), PlantError> {
        self.airframe.validate()?;
        self.battery.validate()?;
        // the motor's supply is the model's v_max: the pack must be able to
        // give it (the sag does not feed back, so a wrong pack would fly as
        // if it were right)
        let nominal = f64::from(self.battery.cells) * crate::battery::NOMINAL_CELL_VOLTAGE;
        let v_max = self.airframe.propulsion.v_max;
        check(
            "battery.cells",
            f64::from(self.battery.cells),
            (0.75..=1.25).contains(&(nominal / v_max)),
            "the pack's nominal voltage (3.7 V per cell) must be within ±25 % of the motor's supply, propulsion.v_max (44.4 V for the Aerosonde: 10 to 15 cells)",
        )?;
        check(
            "physics_hz",
            self.physics_hz,
            (100.0..=20_000.0).contains(&self.physics_hz),
            "must be in 100..20000 Hz",
        )?;
        for (i, s) in self.servos.iter().enumerate() {
            s.validate(&format!("servos[{i}]"))?;
        }
        check("esc_tau", self.esc_tau, self.esc_tau >= 0.0, "must be ≥ 0")?;
        self.sensors.validate()?;
        if self.faults.len() > MAX_FAULTS {
            return Err(PlantError::FaultSpec {
                spec: format!("{} faults", self.faults.len()),
                reason: format!("at most {MAX_FAULTS} faults"),
            });
        }
        let l = &self.launch;
        check("launch.force", l.force, l.force >= 0.0, "must be ≥ 0")?;
        check(
            "launch.duration",
            l.duration,
            l.duration >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "launch.rail_pitch",
            l.rail_pitch,
            l.rail_pitch.abs() < 0.8,
            "must be within ±0.8 rad",
        )?;
        check("launch.heading", l.heading, true, "must be finite")?;
        check("launch.height", l.height, l.height >= 0.0, "must be ≥ 0")?;
        check(
            "command_timeout",
            self.command_timeout,
            self.command_timeout > 0.0,
            "must be > 0",
        )?;
        Ok(())
    }
}

/// Why a flight ended in a crash.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cause", rename_all = "snake_case")]
pub enum Crash {
    /// Touched down too fast.
    SinkRate {
        /// Sink rate at contact (m/s).
        sink_rate: f64,
    },
    /// Touched down banked.
    Bank {
        /// Bank at contact (rad).
        bank: f64,
    },
    /// Touched down nose first.
    Pitch {
        /// Pitch at contact (rad).
        pitch: f64,
    },
    /// The state became non-finite (diverged).
    Diverged,
}

impl std::fmt::Display for Crash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Crash::SinkRate { sink_rate } => {
                write!(f, "hit the ground sinking at {sink_rate:.2} m/s")
            }
            Crash::Bank { bank } => {
                write!(f, "touched the ground banked {:.1}°", bank.to_degrees())
            }
            Crash::Pitch { pitch } => write!(
                f,
                "touched the ground nose first (pitch {:.1}°)",
                pitch.to_degrees()
            ),
            Crash::Diverged => write!(f, "the simulation diverged (non-finite state)"),
        }
    }
}

/// The true vehicle state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Truth {
    /// Time (s).
    pub time: f64,
    /// Position NED (m).
    pub pos: [f64; 3],
    /// Velocity NED (m/s).
    pub vel: [f64; 3],
    /// Roll, pitch, yaw (rad).
    pub euler: [f64; 3],
    /// Body rates (rad/s).
    pub rates: [f64; 3],
    /// Airspeed (m/s).
    pub va: f64,
    /// Angle of attack (rad).
    pub alpha: f64,
    /// Sideslip (rad).
    pub beta: f64,
    /// Surface positions.
    pub surfaces: Surfaces,
    /// Throttle actually applied.
    pub throttle: f64,
    /// Motor speed (rad/s).
    pub motor_omega: f64,
    /// Motor (winding) current (A).
    pub motor_current: f64,
    /// The ESC's input current, drawn from the battery (A).
    pub esc_current: f64,
    /// Battery terminal voltage (V).
    pub battery_voltage: f64,
    /// Battery current: motor, servos and avionics (A).
    pub battery_current: f64,
    /// Battery state of charge (0..1).
    pub battery_soc: f64,
}

/// The plant's status.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantStatus {
    /// Still on the catapult rail.
    pub on_rail: bool,
    /// In contact with the ground.
    pub on_ground: bool,
    /// Has left the ground at least once.
    pub has_flown: bool,
    /// The crash that ended the flight, if any.
    pub crash: Option<Crash>,
    /// Active faults.
    pub active_faults: ActiveFaults,
    /// Servos in STANDBY (bit per surface) after a command timeout.
    pub standby: u8,
}

/// The plant.
#[derive(Debug, Clone)]
pub struct Plant {
    cfg: PlantConfig,
    gm: Gammas,
    aero: AeroConstants,
    dt: f64,
    x: StateVec,
    time: f64,
    servos: [Servo; 4],
    throttle: f64,
    throttle_fault: Option<FaultKind>,
    cmd: SurfaceCommands,
    last_cmd_time: f64,
    wind: Wind,
    sensors: Sensors,
    faults: [Option<Fault>; MAX_FAULTS],
    fault_active: [bool; MAX_FAULTS],
    status: PlantStatus,
    truth: Truth,
    specific_force: [f64; 3],
    battery: Battery,
    /// The ESC's current from the pack (A).
    esc_input_current: f64,
    /// Surfaces whose deflection is measured on real hardware (a HIL
    /// bench) rather than modelled: the value set by
    /// [`Plant::set_external_surface`], in bus order.
    external: [Option<f64>; 4],
}

impl Plant {
    /// Validates the configuration and places the aircraft on the rail.
    pub fn new(cfg: PlantConfig) -> Result<Self, PlantError> {
        cfg.validate()?;
        let dt = 1.0 / cfg.physics_hz;
        let mut rng = Rng::new(cfg.seed);
        let servos = [0, 1, 2, 3].map(|i| Servo::new(cfg.servos[i], dt, 0.0, rng.fork()));
        let wind = Wind::new(cfg.wind, rng.fork());
        let sensors = Sensors::new(cfg.sensors, dt, rng.fork());
        let mut faults = [None; MAX_FAULTS];
        for (slot, f) in faults.iter_mut().zip(cfg.faults.iter()) {
            *slot = Some(*f);
        }
        let l = cfg.launch;
        let mut x = [0.0; NX];
        x[2] = -l.height;
        let q = quat_from_euler(0.0, l.rail_pitch, l.heading);
        x[6..10].copy_from_slice(&q);
        let mut p = Self {
            gm: Gammas::new(&cfg.airframe),
            aero: AeroConstants::new(&cfg.airframe),
            dt,
            x,
            time: 0.0,
            servos,
            throttle: 0.0,
            throttle_fault: None,
            cmd: SurfaceCommands::default(),
            last_cmd_time: 0.0,
            wind,
            sensors,
            faults,
            fault_active: [false; MAX_FAULTS],
            status: PlantStatus {
                on_rail: l.duration > 0.0,
                ..PlantStatus::default()
            },
            truth: Truth::default(),
            specific_force: [0.0; 3],
            battery: Battery::new(cfg.battery),
            esc_input_current: 0.0,
            external: [None; 4],
            cfg,
        };
        p.activate_faults();
        p.update_truth(&loads(
            &p.cfg.airframe,
            &p.x,
            &WindInput::default(),
            &Surfaces::default(),
            0.0,
        ));
        p.sample_sensors();
        Ok(p)
    }

    /// A plant started in free flight from state `x` (e.g. a trim point),
    /// with the servos and throttle at the given positions.
    pub fn new_in_flight(
        cfg: PlantConfig,
        x: StateVec,
        surfaces: Surfaces,
        throttle: f64,
    ) -> Result<Self, PlantError> {
        let mut cfg = cfg;
        cfg.launch.duration = 0.0;
        let mut p = Self::new(cfg)?;
        p.x = x;
        let pos = [
            surfaces.left_aileron,
            surfaces.right_aileron,
            surfaces.elevator,
            surfaces.rudder,
        ];
        let mut rng = Rng::new(p.cfg.seed ^ 0x5EED);
        p.servos = [0, 1, 2, 3].map(|i| Servo::new(p.cfg.servos[i], p.dt, pos[i], rng.fork()));
        p.throttle = throttle;
        p.cmd = SurfaceCommands {
            left_aileron: pos[0],
            right_aileron: pos[1],
            elevator: pos[2],
            rudder: pos[3],
            throttle,
        };
        p.status.on_rail = false;
        p.status.has_flown = true;
        p.activate_faults();
        let l = p.current_loads();
        p.update_truth(&l);
        p.sample_sensors();
        Ok(p)
    }

    /// The physics step (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Latches new actuator commands (they act from the next step).
    pub fn set_commands(&mut self, c: &SurfaceCommands) {
        self.cmd = *c;
        self.last_cmd_time = self.time;
    }

    /// Adds a fault while running (onset clamped to now or later).
    pub fn inject(&mut self, f: Fault) -> Result<(), PlantError> {
        if f.channel != Channel::Throttle && self.external[f.channel.index()].is_some() {
            return Err(PlantError::FaultSpec {
                spec: f.to_string(),
                reason: "that surface is hardware in the loop: its faults are the hardware's (`hil servos`: stuck, silent)".into(),
            });
        }
        match self.faults.iter_mut().find(|s| s.is_none()) {
            Some(slot) => {
                *slot = Some(Fault {
                    at: f.at.max(self.time),
                    ..f
                });
                self.activate_faults();
                Ok(())
            }
            None => Err(PlantError::FaultSpec {
                spec: f.to_string(),
                reason: format!("at most {MAX_FAULTS} faults"),
            }),
        }
    }

    fn activate_faults(&mut self) {
        for i in 0..MAX_FAULTS {
            let Some(f) = self.faults[i] else { continue };
            if self.fault_active[i] || f.at > self.time + 1e-12 {
                continue;
            }
            self.fault_active[i] = true;
            self.status.active_faults.insert(&f);
            match f.channel {
                Channel::Throttle => self.throttle_fault = Some(f.kind),
                c => self.servos[c.index()].inject(f.kind),
            }
        }
    }

    fn surfaces_effective(&self) -> Surfaces {
        let s = |i: usize| self.external[i].unwrap_or(self.servos[i].effective_position());
        Surfaces {
            left_aileron: s(0),
            right_aileron: s(1),
            elevator: s(2),
            rudder: s(3),
        }
    }

    /// The deflection of surface `index` (bus order) as measured on the
    /// real servo of a HIL bench (rad), or `None` to model it again. A
    /// measured surface replaces the servo model in the aerodynamics and in
    /// the truth; its modelled servo neither moves nor draws current from
    /// the battery (a bench servo has its own supply), and its faults are
    /// the hardware's, not the plant's.
    pub fn set_external_surface(&mut self, index: usize, deflection: Option<f64>) {
        let Some(e) = self.external.get_mut(index) else {
            return;
        };
        match deflection {
            None => *e = None,
            Some(v) if v.is_finite() => *e = Some(v),
            Some(_) => {} // a non-finite reading keeps the last one
        }
    }

    /// Which surfaces are measured rather than modelled (bit = bus order).
    pub fn external_surfaces(&self) -> u8 {
        self.external
            .iter()
            .enumerate()
            .fold(0, |m, (i, e)| m | (u8::from(e.is_some()) << i))
    }

    fn wind_input(&self) -> WindInput {
        WindInput {
            steady_ned: self.wind.steady_ned(),
            gust_body: self.wind.gust_body(),
        }
    }

    fn current_loads(&self) -> crate::rigid_body::Loads {
        loads(
            &self.cfg.airframe,
            &self.x,
            &self.wind_input(),
            &self.surfaces_effective(),
            self.throttle,
        )
    }

    /// One step of the servos alone while the aircraft waits on its
    /// catapult (before launch): the servos follow their commands, as a
    /// real airframe's do on the ground (an actuator test), and the sim
    /// clock stays at zero. Does nothing once launched.
    pub fn step_servos_on_catapult(&mut self) {
        if !self.status.on_rail || self.status.has_flown || self.time > 0.0 {
            return;
        }
        let dt = self.dt;
        let cmds = [
            self.cmd.left_aileron,
            self.cmd.right_aileron,
            self.cmd.elevator,
            self.cmd.rudder,
        ];
        for (s, c) in self.servos.iter_mut().zip(cmds) {
            s.set_standby(false);
            s.step(c, dt);
        }
    }

    /// One physics step.
    pub fn step(&mut self) {
        if self.status.crash.is_some() {
            return;
        }
        let dt = self.dt;
        self.time += dt;
        self.activate_faults();

        let thr_eff = self.step_actuators(dt);

        // Environment.
        self.wind.step(dt, -self.x[2]);
        let wind = self.wind_input();
        let surf = self.surfaces_effective();
        let af = &self.cfg.airframe;
        let mass = af.mass.mass;
        let gm = self.gm;
        let aero = self.aero;
        let ground = self.cfg.ground;
        let on_rail = self.status.on_rail;
        let launch = self.cfg.launch;

        let x0 = self.x;
        let airborne_before = -x0[2] > 0.0;
        let prop =
            crate::propulsion::propeller(&af.propulsion, af.geometry.rho, self.truth.va, thr_eff);
        let mut f = |x: &StateVec| -> StateVec {
            let l = loads_with_prop(af, &aero, x, &wind, &surf, prop);
            let mut force = l.force;
            let mut moment = l.moment;
            if on_rail {
                return rail_derivative(x, force[0] + launch.force, mass);
            }
            if -x[2] <= 0.0 {
                ground_reaction(
                    x,
                    mass,
                    af.geometry.g,
                    ground.friction,
                    &mut force,
                    &mut moment,
                );
            }
            derivative(mass, &gm, x, force, moment)
        };
        let mut x1 = rk4(&x0, dt, &mut f);

        if !x1.iter().all(|v| v.is_finite()) {
            self.status.crash = Some(Crash::Diverged);
            return;
        }
        if on_rail && self.time >= launch.duration {
            self.status.on_rail = false;
            self.status.has_flown = true;
        }
        self.touch_down(&mut x1, airborne_before);
        self.x = x1;
        // Truth and sensors at the new state, with this step's propeller.
        let l = loads_with_prop(&self.cfg.airframe, &self.aero, &self.x, &wind, &surf, prop);
        let servos: f64 = self
            .servos
            .iter()
            .zip(self.external)
            .filter(|(_, e)| e.is_none())
            .map(|(s, _)| s.current())
            .sum();
        // the ESC draws from the pack the power it gives the motor: its
        // input current is the winding current scaled by the duty cycle
        // (v_in / V_pack) and its efficiency
        let v_in = self.cfg.airframe.propulsion.v_max * thr_eff.clamp(0.0, 1.0);
        let v_pack = self.battery.voltage().max(1.0);
        let esc = prop.current * v_in / (v_pack * self.cfg.battery.esc_efficiency);
        self.esc_input_current = esc;
        self.battery
            .step(esc + servos + self.cfg.battery.avionics_current, dt);
        self.update_truth(&l);
        self.sample_sensors();
    }

    /// Servos and ESC for one step: standby on a command timeout, the
    /// throttle's faults. Returns the effective throttle.
    fn step_actuators(&mut self, dt: f64) -> f64 {
        let timed_out =
            self.time - self.last_cmd_time > self.cfg.command_timeout && !self.status.on_rail;
        let cmds = [
            self.cmd.left_aileron,
            self.cmd.right_aileron,
            self.cmd.elevator,
            self.cmd.rudder,
        ];
        self.status.standby = 0;
        for (i, s) in self.servos.iter_mut().enumerate() {
            if self.external[i].is_some() {
                continue; // the real servo moves on its own
            }
            s.set_standby(timed_out);
            if timed_out {
                self.status.standby |= 1 << i;
            }
            s.step(cmds[i], dt);
        }
        let thr_cmd = if timed_out {
            0.0
        } else {
            self.cmd.throttle.clamp(0.0, 1.0)
        };
        let thr_cmd = if thr_cmd.is_finite() { thr_cmd } else { 0.0 };
        match self.throttle_fault {
            Some(FaultKind::Stuck { value }) => self.throttle = value,
            Some(FaultKind::Dropout) => {}
            Some(FaultKind::SlewLoss { factor }) => {
                self.throttle +=
                    (thr_cmd - self.throttle) * (dt / self.cfg.esc_tau.max(dt) * factor).min(1.0)
            }
            _ => {
                self.throttle +=
                    (thr_cmd - self.throttle) * (dt / self.cfg.esc_tau.max(dt)).min(1.0)
            }
        }
        match self.throttle_fault {
            Some(FaultKind::LossOfEffectiveness { factor }) => self.throttle * factor,
            _ => self.throttle,
        }
    }

    /// On the ground after this step (`x1`): a touch-down judged for a
    /// crash (sink rate, bank, pitch), the state kept out of the ground.
    fn touch_down(&mut self, x1: &mut StateVec, airborne_before: bool) {
        let h1 = -x1[2];
        if !self.status.on_rail && h1 <= 0.0 {
            if airborne_before && self.status.has_flown && !self.status.on_ground {
                let r = rotation([x1[6], x1[7], x1[8], x1[9]]);
                let v_ned = mul(&r, [x1[3], x1[4], x1[5]]);
                let e = euler([x1[6], x1[7], x1[8], x1[9]]);
                let g = self.cfg.ground;
                if v_ned[2] > g.max_sink_rate {
                    self.status.crash = Some(Crash::SinkRate {
                        sink_rate: v_ned[2],
                    });
                } else if e[0].abs() > g.max_bank {
                    self.status.crash = Some(Crash::Bank { bank: e[0] });
                } else if e[1] < g.min_pitch {
                    self.status.crash = Some(Crash::Pitch { pitch: e[1] });
                }
            }
            self.status.on_ground = true;
            // Never through the ground: the spring keeps penetration to cm;
            // clamp anything beyond 0.2 m.
            if h1 < -0.2 {
                x1[2] = 0.2;
            }
        } else if h1 > 0.05 {
            self.status.on_ground = false;
        }
    }

    fn update_truth(&mut self, l: &crate::rigid_body::Loads) {
        let x = &self.x;
        let e = [x[6], x[7], x[8], x[9]];
        let r = rotation(e);
        let v = mul(&r, [x[3], x[4], x[5]]);
        let m = self.cfg.airframe.mass.mass;
        let g = self.cfg.airframe.geometry.g;
        let fg = crate::rigid_body::mul_t(&r, [0.0, 0.0, m * g]);
        // Specific force: everything but gravity (what an accelerometer feels).
        self.specific_force = if self.status.on_rail {
            let ax = (l.force[0] + self.cfg.launch.force) / m;
            [ax - fg[0] / m, 0.0 - fg[1] / m, -fg[2] / m]
        } else {
            [
                (l.force[0] - fg[0]) / m,
                (l.force[1] - fg[1]) / m,
                (l.force[2] - fg[2]) / m,
            ]
        };
        self.truth = Truth {
            time: self.time,
            pos: [x[0], x[1], x[2]],
            vel: v,
            euler: euler(e),
            rates: [x[10], x[11], x[12]],
            va: l.air.va,
            alpha: l.air.alpha,
            beta: l.air.beta,
            surfaces: {
                let s = |i: usize| self.external[i].unwrap_or(self.servos[i].position());
                Surfaces {
                    left_aileron: s(0),
                    right_aileron: s(1),
                    elevator: s(2),
                    rudder: s(3),
                }
            },
            throttle: self.throttle,
            motor_omega: l.prop.omega,
            motor_current: l.prop.current,
            esc_current: self.esc_input_current,
            battery_voltage: self.battery.voltage(),
            battery_current: self.battery.current(),
            battery_soc: self.battery.soc(),
        };
    }

    fn sample_sensors(&mut self) {
        let t = &self.truth;
        let st = SensorTruth {
            euler: t.euler,
            rates: t.rates,
            specific_force: self.specific_force,
            va: t.va,
            rho: self.cfg.airframe.geometry.rho,
            pos: t.pos,
            vel: t.vel,
        };
        self.sensors.step(&st, self.dt);
    }

    /// The true state.
    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    /// The raw state vector.
    pub fn state(&self) -> &StateVec {
        &self.x
    }

    /// The latest sensor samples.
    pub fn sensors(&self) -> &SensorOutputs {
        self.sensors.outputs()
    }

    /// Feedback of the four servos (draws feedback noise).
    pub fn servo_feedback(&mut self) -> [ServoFeedback; 4] {
        [0, 1, 2, 3].map(|i| self.servos[i].feedback())
    }

    /// The status (crash, ground, faults).
    pub fn status(&self) -> &PlantStatus {
        &self.status
    }
}

/// The state derivative on the launch rail: only the along-rail (body x)
/// force `force_x` acts, and the aircraft cannot slide backwards.
fn rail_derivative(x: &StateVec, force_x: f64, mass: f64) -> StateVec {
    let mut xd = [0.0; NX];
    let ax = force_x / mass;
    let u = x[3];
    xd[3] = ax.max(if u > 0.0 { f64::NEG_INFINITY } else { 0.0 });
    let r = rotation([x[6], x[7], x[8], x[9]]);
    let pd = mul(&r, [u, 0.0, 0.0]);
    xd[0] = pd[0];
    xd[1] = pd[1];
    xd[2] = pd[2];
    xd
}

/// Ground contact at or below the ground (height −x[2] ≤ 0): a damped
/// spring normal force, Coulomb friction (or a stiff stop when nearly
/// still), and gear/belly moments that level and damp the airframe.
fn ground_reaction(
    x: &StateVec,
    mass: f64,
    g: f64,
    friction: f64,
    force: &mut [f64; 3],
    moment: &mut [f64; 3],
) {
    let h = -x[2];

    let r = rotation([x[6], x[7], x[8], x[9]]);
    let v_ned = mul(&r, [x[3], x[4], x[5]]);
    let k = mass * g / 0.02;
    let c = 2.0 * 0.7 * (k * mass).sqrt();
    let normal = (k * (-h) + c * v_ned[2]).max(0.0);
    let vh = (v_ned[0] * v_ned[0] + v_ned[1] * v_ned[1]).sqrt();
    let (fnx, fny) = if vh > 0.05 {
        (
            -friction * normal * v_ned[0] / vh,
            -friction * normal * v_ned[1] / vh,
        )
    } else {
        (-v_ned[0] * mass * 20.0, -v_ned[1] * mass * 20.0)
    };
    let fb = crate::rigid_body::mul_t(&r, [fnx, fny, -normal]);
    for i in 0..3 {
        force[i] += fb[i];
    }
    // Gear/belly contact levels the airframe and damps rotation.
    let e = euler([x[6], x[7], x[8], x[9]]);
    let kr = normal * 0.5;
    moment[0] += -kr * e[0] - 0.2 * normal * x[10];
    moment[1] += -kr * e[1] - 0.2 * normal * x[11];
    moment[2] += -0.2 * normal * x[12];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catapult_launches_to_flying_speed() {
        let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
        p.set_commands(&SurfaceCommands {
            throttle: 1.0,
            ..Default::default()
        });
        while p.status().on_rail {
            p.step();
        }
        let t = p.truth();
        assert!(t.va > 15.0, "release speed {}", t.va);
        assert!(-t.pos[2] > 1.0);
    }

    #[test]
    fn unpowered_dive_into_the_ground_is_a_crash_and_never_passes_through() {
        let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
        // full nose-down elevator after launch
        let cmd = SurfaceCommands {
            elevator: 0.5,
            throttle: 0.0,
            ..Default::default()
        };
        for _ in 0..20_000 {
            p.set_commands(&cmd);
            p.step();
            assert!(
                p.truth().pos[2] < 0.25,
                "below ground: {}",
                p.truth().pos[2]
            );
            if p.status().crash.is_some() {
                break;
            }
        }
        assert!(p.status().crash.is_some(), "{:?}", p.status());
    }

    #[test]
    fn command_timeout_puts_servos_in_standby() {
        let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
        p.set_commands(&SurfaceCommands {
            throttle: 1.0,
            ..Default::default()
        });
        for _ in 0..1200 {
            p.step();
        }
        assert_eq!(p.status().standby, 0b1111);
        assert!(p.servo_feedback()[0].status & crate::servo::status::STANDBY != 0);
        p.set_commands(&SurfaceCommands::default());
        p.step();
        assert_eq!(p.status().standby, 0);
    }

    #[test]
    fn the_esc_draws_from_the_pack_the_power_it_gives_the_motor() {
        let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
        for _ in 0..400 {
            p.set_commands(&SurfaceCommands {
                throttle: 0.5,
                ..Default::default()
            });
            p.step();
        }
        let t = *p.truth();
        assert!((t.throttle - 0.5).abs() < 1e-3, "{t:?}");
        let v_in = 44.4 * 0.5;
        let expected = t.motor_current * v_in / (t.battery_voltage * 0.95);
        // the pack's voltage of the step before: within a millivolt's worth
        assert!((t.esc_current - expected).abs() < 0.01 * expected, "{t:?}");
        assert!(
            t.esc_current < t.motor_current,
            "half duty: less from the pack"
        );
        assert!(t.battery_current > t.esc_current, "servos and avionics too");
    }

    #[test]
    fn a_pack_that_cannot_supply_the_motor_is_refused() {
        for cells in [1, 8, 16] {
            let mut c = PlantConfig::aerosonde(1);
            c.battery.cells = cells.min(14);
            if cells == 16 {
                c.airframe.propulsion.v_max = 30.0; // 14S is too much for it
            }
            let e = Plant::new(c).expect_err("refused").to_string();
            assert!(e.contains("battery.cells") && e.contains("v_max"), "{e}");
        }
        for cells in [10, 12, 14] {
            let mut c = PlantConfig::aerosonde(1);
            c.battery.cells = cells;
            assert!(Plant::new(c).is_ok(), "{cells} cells");
        }
    }

    #[test]
    fn a_measured_surface_replaces_the_servo_model() {
        let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
        p.set_commands(&SurfaceCommands {
            left_aileron: 0.2,
            throttle: 1.0,
            ..Default::default()
        });
        p.set_external_surface(0, Some(-0.1));
        p.set_external_surface(9, Some(1.0)); // no such surface: ignored
        for _ in 0..200 {
            p.step();
        }
        assert_eq!(p.external_surfaces(), 0b0001);
        // the measured deflection, not the command, is the truth
        assert_eq!(p.truth().surfaces.left_aileron, -0.1);
        p.set_external_surface(0, Some(f64::NAN));
        p.step();
        assert_eq!(p.truth().surfaces.left_aileron, -0.1, "NaN keeps the last");
        // the modelled servo stood still meanwhile; modelled again, it moves
        p.set_external_surface(0, None);
        assert_eq!(p.external_surfaces(), 0);
        for _ in 0..200 {
            p.step();
        }
        assert!(p.truth().surfaces.left_aileron > 0.15);
    }

    #[test]
    fn a_measured_surface_acts_in_the_aerodynamics() {
        let roll_after = |external: Option<f64>| {
            let mut p = Plant::new(PlantConfig::aerosonde(1)).expect("valid");
            p.set_commands(&SurfaceCommands {
                throttle: 1.0,
                ..Default::default()
            });
            while p.status().on_rail {
                p.step();
            }
            p.set_external_surface(0, external);
            p.set_external_surface(1, external.map(|v| -v));
            for _ in 0..300 {
                p.step();
            }
            p.truth().rates[0]
        };
        // left trailing edge down, right up: a positive roll
        assert!(roll_after(Some(0.1)) > roll_after(None) + 0.1);
    }

    #[test]
    fn invalid_config_is_rejected() {
        let mut c = PlantConfig::aerosonde(1);
        c.physics_hz = 0.0;
        assert!(
            matches!(Plant::new(c), Err(PlantError::InvalidParam { ref field, .. }) if field == "physics_hz")
        );
    }
}

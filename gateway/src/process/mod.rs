//! The real-time processes of the bench, each a thin composition of the
//! layers below: `hil gateway` (the control path in a SCHED_FIFO thread
//! on SocketCAN, a logger thread beside it), `hil plant` (the plant node
//! at 1 kHz) and `hil latency` (the control loop without CAN). All three
//! run their cycles through [`crate::rt::cycle::run`], and all take a stop
//! flag that the binary's signal handler sets.

pub mod actuator_test;
pub mod gateway;
pub mod latency;
pub mod logger;
pub mod plant;
pub mod servos;

use std::sync::atomic::{AtomicBool, Ordering};

use crate::bus::socketcan::SocketCanPort;
use crate::error::GatewayError;

/// Calls `each` with every line of standard input, trimmed (empty ones
/// too), until it ends or cannot be read: the command threads of `hil
/// plant`, `hil servos` and `hil gateway`.
pub fn each_stdin_line(mut each: impl FnMut(&str)) {
    let mut line = String::new();
    while std::io::stdin()
        .read_line(&mut line)
        .map(|n| n > 0)
        .unwrap_or(false)
    {
        each(line.trim());
        line.clear();
    }
}

/// The IDs of the messages that carry a command channel of `profile`'s
/// bus map (what the plant receives), or, `commands = false`, of every
/// other message but the gateway's own status frames (what the gateway
/// receives). Decided by the bus map, not by the DBC's node names, which
/// are the airframe maker's.
fn ids_of(profile: &crate::profile::Profile, commands: bool) -> Vec<(u32, bool)> {
    // DroneCAN IDs carry the source node and priority: receive every
    // frame and let the link keep the transfers it decodes.
    let Ok(d) = profile.dbc() else {
        return Vec::new();
    };
    let carries_command = |i: usize| {
        d.map
            .routes()
            .any(|(c, r)| r.message == i && crate::bus::codec::is_command(c))
    };
    let own = [
        crate::bus::frames::GatewayStatus::MESSAGE,
        crate::bus::frames::GatewaySetpoints::MESSAGE,
    ];
    d.db.messages
        .iter()
        .enumerate()
        .filter(|(i, m)| {
            if commands {
                carries_command(*i)
            } else {
                !carries_command(*i) && !own.contains(&m.name.as_str())
            }
        })
        .map(|(_, m)| (m.id, m.extended))
        .collect()
}

/// What the gateway receives of `profile`'s messages.
fn gateway_rx_ids(profile: &crate::profile::Profile) -> Vec<(u32, bool)> {
    ids_of(profile, false)
}

/// What the plant receives: the command messages, the gateway's status
/// and setpoints (the truth is judged at each setpoint frame; on a HIL
/// bench they carry the simulated motor's arming and throttle) and, on a
/// HIL bench, the hardware servos' feedback.
fn plant_rx_ids(profile: &crate::profile::Profile) -> Vec<(u32, bool)> {
    let mut ids = ids_of(profile, true);
    let hw = profile.hardware;
    if let Ok(d) = profile.dbc() {
        let mut extra: Vec<usize> = dbc::Surface::ALL
            .into_iter()
            .filter(|s| hw.surface(*s))
            .filter_map(|s| d.map.route(s.position()).map(|r| r.message))
            .collect();
        // a hardware ESC's report, logged beside the simulated motor's
        if hw.esc {
            extra.extend(d.map.route(dbc::Channel::EscRpm).map(|r| r.message));
        }
        for name in [
            crate::bus::frames::GatewayStatus::MESSAGE,
            crate::bus::frames::GatewaySetpoints::MESSAGE,
        ] {
            extra.extend(d.db.index_of_name(name));
        }
        for i in extra {
            let m = &d.db.messages[i];
            if !ids.contains(&(m.id, m.extended)) {
                ids.push((m.id, m.extended));
            }
        }
    }
    ids
}

/// What `hil servos` receives: the commands of the servos it emulates.
fn servo_rx_ids(profile: &crate::profile::Profile, surfaces: u8) -> Vec<(u32, bool)> {
    let Ok(d) = profile.dbc() else {
        return Vec::new();
    };
    let mut ids = Vec::new();
    for s in dbc::Surface::ALL {
        if surfaces & (1 << s.index()) == 0 {
            continue;
        }
        if let Some(r) = d.map.route(s.command()) {
            let m = &d.db.messages[r.message];
            if !ids.contains(&(m.id, m.extended)) {
                ids.push((m.id, m.extended));
            }
        }
    }
    ids
}

/// Opens a SocketCAN interface receiving only the frames with `ids`.
fn open_can(iface: &str, ids: &[(u32, bool)]) -> Result<SocketCanPort, GatewayError> {
    SocketCanPort::open(iface, ids).map_err(|source| GatewayError::CanOpen {
        iface: iface.to_string(),
        hint: match source.raw_os_error() {
            Some(libc::ENODEV) if iface.starts_with("vcan") => {
                " does not exist; create virtual ones with `sudo ./vcan-setup.sh` \
                 (see the README), or name a real one with --can"
            }
            Some(libc::ENODEV) => {
                " does not exist; a real CAN interface is brought up with \
                 `sudo ip link set IFACE up type can bitrate 1000000 restart-ms 100` \
                 (`ip link` lists them)"
            }
            Some(libc::ENETDOWN) => {
                " is down; bring it up: `sudo ip link set IFACE up` (real CAN: \
                 `type can bitrate 1000000 restart-ms 100`)"
            }
            _ => "",
        },
        source,
    })
}

/// Sets a flag when dropped (also while unwinding from a panic), so the
/// thread waiting on it ends however the setter's thread ends.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

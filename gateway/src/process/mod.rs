//! The real-time processes of the bench, each a thin composition of the
//! layers below: `hil gateway` (the control path in a SCHED_FIFO thread
//! on SocketCAN, a logger thread beside it), `hil plant` (the plant node
//! at 1 kHz) and `hil latency` (the control loop without CAN). All three
//! run their cycles through [`crate::rt::cycle::run`], and all take a stop
//! flag that the binary's signal handler sets.

pub mod gateway;
pub mod latency;
pub mod logger;
pub mod plant;

use std::sync::atomic::{AtomicBool, Ordering};

use crate::bus::socketcan::SocketCanPort;
use crate::error::GatewayError;

/// Opens a SocketCAN interface receiving only the frames of `db` that
/// the other node sends: those not transmitted by `own_node` (`accept_own
/// = false`), or only those it transmits (`accept_own = true`).
fn open_can(
    iface: &str,
    db: &dbc::Database,
    own_node: &str,
    accept_own: bool,
) -> Result<SocketCanPort, GatewayError> {
    let ids: Vec<(u32, bool)> = db
        .messages
        .iter()
        .filter(|m| (m.transmitter.as_deref() == Some(own_node)) == accept_own)
        .map(|m| (m.id, m.extended))
        .collect();
    SocketCanPort::open(iface, &ids).map_err(|source| GatewayError::CanOpen {
        iface: iface.to_string(),
        hint: if source.raw_os_error() == Some(libc::ENODEV) {
            " does not exist; create virtual ones with `sudo ./vcan-setup.sh` \
             (see the README), or name a real one with --can"
        } else {
            ""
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

//! The SocketCAN transport: a non-blocking raw CAN socket with receive
//! filters on the DBC's IDs, error frames enabled and decoded into a bus
//! state, kernel receive timestamps, latest-value-wins retransmission on
//! `ENOBUFS`, and automatic reopening after bus-off or interface down/up.

use std::io::ErrorKind;

use socketcan::errors::{CanError, ControllerProblems, ErrorCause};
use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame as _, Socket, SocketOptions};

use crate::bus::port::{CanPort, RxFrame, TransportStats};

/// The controller's state as seen through error frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum BusState {
    /// No problem reported.
    #[default]
    Active,
    /// Error counters above 96.
    Warning,
    /// Error counters above 127.
    Passive,
    /// Bus off (the socket is reopened).
    Off,
    /// The socket could not be opened or the interface is down.
    Down,
}

/// Error-frame and socket counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct BusErrors {
    /// Error frames received.
    pub error_frames: u64,
    /// Bus-off events.
    pub bus_off: u64,
    /// Error-passive events.
    pub passive: u64,
    /// Socket reopen attempts that succeeded.
    pub reopened: u64,
    /// Read or write errors other than "would block".
    pub io_errors: u64,
    /// Remote frames received (ignored).
    pub remote_frames: u64,
}

/// The bus state an error frame reports, from socketcan's own decoding
/// of it: bus off; else the controller's passive, warning or active flag;
/// else active after a restart; anything else counts as a warning.
pub fn bus_state_of(e: &CanError) -> BusState {
    if e.causes().any(|c| matches!(c, ErrorCause::BusOff)) {
        return BusState::Off;
    }
    if let Some(p) = e.controller() {
        if p.intersects(ControllerProblems::RX_PASSIVE | ControllerProblems::TX_PASSIVE) {
            return BusState::Passive;
        }
        if p.intersects(ControllerProblems::RX_WARNING | ControllerProblems::TX_WARNING) {
            return BusState::Warning;
        }
        if p.contains(ControllerProblems::ACTIVE) {
            return BusState::Active;
        }
    }
    if e.causes().any(|c| matches!(c, ErrorCause::Restarted)) {
        return BusState::Active;
    }
    BusState::Warning
}

const PENDING: usize = 16;

/// A non-blocking raw CAN socket on one interface, reopened after bus-off
/// or interface down/up.
pub struct SocketCanPort {
    iface: String,
    ids: Vec<(u32, bool)>,
    sock: Option<CanSocket>,
    stats: TransportStats,
    errors: BusErrors,
    state: BusState,
    pending: [Option<dbc::Frame>; PENDING],
    retry_at: f64,
    clock: fn() -> f64,
    last_kernel_stamp: f64,
    stamped: u64,
}

use crate::rt::clock::monotonic;

impl SocketCanPort {
    /// Opens `iface`, accepting only the given IDs (empty: everything).
    pub fn open(iface: &str, ids: &[(u32, bool)]) -> std::io::Result<Self> {
        let mut p = Self {
            iface: iface.to_string(),
            ids: ids.to_vec(),
            sock: None,
            stats: TransportStats::default(),
            errors: BusErrors::default(),
            state: BusState::Down,
            pending: [None; PENDING],
            retry_at: 0.0,
            clock: monotonic,
            last_kernel_stamp: f64::NAN,
            stamped: 0,
        };
        p.sock = Some(p.open_socket()?);
        p.state = BusState::Active;
        Ok(p)
    }

    fn open_socket(&self) -> std::io::Result<CanSocket> {
        let s = CanSocket::open(&self.iface)?;
        s.set_nonblocking(true)?;
        if !self.ids.is_empty() {
            let filters: Vec<CanFilter> = self
                .ids
                .iter()
                .map(|&(id, ext)| {
                    if ext {
                        CanFilter::new(
                            id | libc::CAN_EFF_FLAG,
                            libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
                        )
                    } else {
                        CanFilter::new(
                            id,
                            libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
                        )
                    }
                })
                .collect();
            s.set_filters(&filters)?;
        }
        s.set_error_filter(libc::CAN_ERR_MASK)?;
        // kernel receive timestamps (SO_TIMESTAMPNS); not fatal if refused
        let _ = s.set_recv_timestamp(true);
        Ok(s)
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The controller's state from the latest error frame.
    pub fn bus_state(&self) -> BusState {
        self.state
    }

    /// Error frames, bus-off and passive events, reopens and I/O errors.
    pub fn errors(&self) -> &BusErrors {
        &self.errors
    }

    /// Kernel receive timestamp (SO_TIMESTAMPNS, Unix time in s) of the
    /// last frame read; NaN if the kernel gave none.
    pub fn last_kernel_stamp(&self) -> crate::bus::port::KernelStamp {
        self.last_kernel_stamp
    }

    /// Sleeps until a frame (or an error frame) is waiting to be read or
    /// `deadline_ns` (CLOCK_MONOTONIC) has passed; true if one is waiting.
    /// A closed socket (interface down) sleeps to the deadline. For the
    /// sensor-triggered control loop: `ppoll` with a nanosecond timeout,
    /// the socket's only blocking call.
    pub fn wait_readable(&self, deadline_ns: i64) -> bool {
        use nix::poll::{PollFd, PollFlags, ppoll};
        use nix::sys::time::TimeSpec;
        use std::os::fd::AsFd as _;
        let left = deadline_ns - crate::rt::clock::now_ns();
        if left <= 0 {
            return false;
        }
        let Some(s) = &self.sock else {
            crate::rt::clock::sleep_until(deadline_ns);
            return false;
        };
        let timeout = TimeSpec::new(left / 1_000_000_000, left % 1_000_000_000);
        let mut fds = [PollFd::new(s.as_fd(), PollFlags::POLLIN)];
        // EINTR or an error: not readable; the caller reads (and counts an
        // error) or waits again until its deadline
        matches!(ppoll(&mut fds, Some(timeout), None), Ok(n) if n > 0)
    }

    /// Frames that carried a kernel timestamp.
    pub fn stamped_frames(&self) -> u64 {
        self.stamped
    }

    fn broken(&mut self, now: f64) {
        self.sock = None;
        self.state = BusState::Down;
        self.retry_at = now + 0.1;
    }

    fn maybe_reopen(&mut self, now: f64) {
        if self.sock.is_none() && now >= self.retry_at {
            match self.open_socket() {
                Ok(s) => {
                    self.sock = Some(s);
                    self.state = BusState::Active;
                    self.errors.reopened += 1;
                }
                Err(_) => self.retry_at = now + 0.1,
            }
        }
    }

    fn write(&mut self, f: &dbc::Frame, now: f64) -> bool {
        let Some(s) = &self.sock else { return false };
        let id: socketcan::Id = if f.extended {
            match socketcan::ExtendedId::new(f.id) {
                Some(e) => e.into(),
                None => return true, // unsendable: drop silently counted below
            }
        } else {
            match socketcan::StandardId::new(f.id as u16) {
                Some(e) => e.into(),
                None => return true,
            }
        };
        let Some(frame) = CanFrame::new(id, f.payload()) else {
            return true;
        };
        match s.write_frame(&frame) {
            Ok(()) => {
                self.stats.sent += 1;
                true
            }
            Err(e)
                if e.kind() == ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::ENOBUFS) =>
            {
                false
            }
            Err(_) => {
                self.errors.io_errors += 1;
                self.broken(now);
                false
            }
        }
    }
}

/// A frame's arrival on the port's clock (`now`, s) from its kernel
/// receive stamp (wall clock, s) and the wall clock now (µs): `now` less
/// the frame's age, however old (a reader starved for seconds sees old
/// feedback as old). A stamp from the future (the wall clock stepped back)
/// or beyond an hour old (stepped forward) is not trusted: the frame is
/// dated `now`.
fn arrival(now: f64, stamp: f64, wall_now_us: u64) -> f64 {
    let age = wall_now_us as f64 * 1e-6 - stamp;
    if (0.0..3600.0).contains(&age) {
        now - age
    } else {
        now
    }
}

/// Error and remote frames one `recv` skips at most before it returns.
const MAX_NON_DATA_PER_RECV: usize = 64;

impl CanPort for SocketCanPort {
    /// Non-blocking send. When the kernel queue is full (`ENOBUFS`), the
    /// frame waits in a one-slot-per-ID table and a newer frame of the same
    /// ID replaces it (latest value wins; the replaced one is counted as
    /// dropped). Waiting frames go first on the next send.
    ///
    /// `_time` is not used: the kernel stamps what goes on the wire, and the
    /// port times its reopen back-off on its own CLOCK_MONOTONIC, because
    /// its callers' clocks differ (the plant node passes sim time).
    fn send(&mut self, f: &dbc::Frame, _time: f64) {
        let now = (self.clock)();
        self.maybe_reopen(now);
        for k in 0..PENDING {
            if let Some(p) = self.pending[k] {
                if self.write(&p, now) {
                    self.pending[k] = None;
                } else {
                    break;
                }
            }
        }
        if self.write(f, now) {
            return;
        }
        let slot = self.pending.iter().position(|p| {
            p.map(|p| p.id == f.id && p.extended == f.extended)
                .unwrap_or(false)
        });
        match slot.or_else(|| self.pending.iter().position(|p| p.is_none())) {
            Some(k) => {
                if self.pending[k].is_some() {
                    self.stats.dropped += 1;
                }
                self.pending[k] = Some(*f);
            }
            None => self.stats.dropped += 1,
        }
    }

    fn recv(&mut self) -> Option<RxFrame> {
        let now = (self.clock)();
        self.maybe_reopen(now);
        // At most this many error and remote frames per call: an error
        // flood cannot hold the caller inside one recv().
        for _ in 0..MAX_NON_DATA_PER_RECV {
            let s = self.sock.as_ref()?;
            match s.read_frame_with_timestamps() {
                Ok((frame, ts)) => {
                    // The frame is dated by its arrival, not by this read:
                    // a reader that was starved sees how old it really is.
                    let mut time = now;
                    if let Some(t) = ts
                        .socket
                        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                    {
                        let stamp = t.as_secs_f64();
                        self.last_kernel_stamp = stamp;
                        self.stamped += 1;
                        time = arrival(now, stamp, crate::rt::clock::utc_now_us());
                    }
                    match frame {
                        CanFrame::Data(d) => {
                            self.stats.received += 1;
                            let f = dbc::Frame::new(d.raw_id(), d.is_extended(), d.data());
                            return Some(RxFrame { frame: f, time });
                        }
                        CanFrame::Remote(_) => self.errors.remote_frames += 1,
                        CanFrame::Error(e) => {
                            if self.on_error_frame(&e.into_error(), now) {
                                return None;
                            }
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return None,
                Err(_) => {
                    self.errors.io_errors += 1;
                    self.broken(now);
                    return None;
                }
            }
        }
        None
    }

    fn stats(&self) -> TransportStats {
        self.stats
    }
}

impl SocketCanPort {
    /// Handles one error frame; true when the socket was closed (bus off).
    fn on_error_frame(&mut self, e: &CanError, now: f64) -> bool {
        self.errors.error_frames += 1;
        let st = bus_state_of(e);
        match st {
            BusState::Off => {
                self.errors.bus_off += 1;
                self.broken(now);
                return true;
            }
            BusState::Passive if self.state != BusState::Passive => self.errors.passive += 1,
            _ => {}
        }
        self.state = st;
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error frame with class bits `class` (linux/can/error.h) and data.
    fn decode(class: u32, data: &[u8]) -> BusState {
        let f = socketcan::CanErrorFrame::new_error(class, data).expect("an error frame");
        bus_state_of(&f.into_error())
    }

    #[test]
    fn error_frames_decode_to_bus_state() {
        const CRTL: u32 = 0x4;
        const PROT: u32 = 0x8;
        const BUSOFF: u32 = 0x40;
        const BUSERROR: u32 = 0x80;
        const RESTARTED: u32 = 0x100;
        assert_eq!(decode(BUSOFF, &[]), BusState::Off);
        assert_eq!(decode(CRTL, &[0, 0x20]), BusState::Passive);
        assert_eq!(decode(CRTL, &[0, 0x08]), BusState::Warning);
        assert_eq!(decode(CRTL | PROT, &[0, 0x40]), BusState::Active);
        assert_eq!(
            decode(PROT | BUSERROR, &[]),
            BusState::Warning,
            "0x88 decodes as flags, not 'unknown'"
        );
        assert_eq!(decode(RESTARTED, &[]), BusState::Active);
    }

    #[test]
    fn a_frame_is_dated_by_its_kernel_stamp_unless_the_wall_clock_jumped() {
        // arrived 30 ms before the read
        let t = arrival(100.0, 1_700_000_000.0, 1_700_000_000_030_000);
        assert!((t - 99.97).abs() < 1e-6, "{t}");
        // starved for 5 s: 5 s old
        let t = arrival(100.0, 1_699_999_995.0, 1_700_000_000_000_000);
        assert!((t - 95.0).abs() < 1e-6, "{t}");
        // a stamp from the future, or a day old (the wall clock stepped): the read's time
        assert_eq!(
            arrival(100.0, 1_700_000_000.5, 1_700_000_000_000_000),
            100.0
        );
        assert_eq!(
            arrival(100.0, 1_699_913_600.0, 1_700_000_000_000_000),
            100.0
        );
    }
}

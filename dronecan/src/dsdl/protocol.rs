//! `uavcan.protocol`: the node heartbeat and node information.

use serde::{Deserialize, Serialize};

use super::{DsdlField, DsdlType};
use crate::bits::{BitReader, BitWriter, sat_u};
use crate::bounded::{BoundedText, BoundedVec};
use crate::error::DroneCanError;

/// `uavcan.protocol.NodeStatus` (341): every node's heartbeat, at least
/// once a second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeStatus {
    /// Seconds since the node started.
    pub uptime_sec: u32,
    /// `HEALTH_*` (2 bits).
    pub health: u8,
    /// `MODE_*` (3 bits).
    pub mode: u8,
    /// Sub-mode (3 bits).
    pub sub_mode: u8,
    /// Vendor-specific status code.
    pub vendor_specific_status_code: u16,
}

impl NodeStatus {
    /// The node works properly.
    pub const HEALTH_OK: u8 = 0;
    /// A minor failure.
    pub const HEALTH_WARNING: u8 = 1;
    /// A major failure.
    pub const HEALTH_ERROR: u8 = 2;
    /// A fatal malfunction.
    pub const HEALTH_CRITICAL: u8 = 3;
    /// Normal operation.
    pub const MODE_OPERATIONAL: u8 = 0;
    /// Starting up.
    pub const MODE_INITIALIZATION: u8 = 1;
    /// Calibration, bootloader and the like.
    pub const MODE_MAINTENANCE: u8 = 2;
    /// Firmware update.
    pub const MODE_SOFTWARE_UPDATE: u8 = 3;
    /// No longer available.
    pub const MODE_OFFLINE: u8 = 7;
    /// A node is offline when its status has not been heard for this long (s).
    pub const OFFLINE_TIMEOUT: f64 = 3.0;
}

impl DsdlField for NodeStatus {
    const MIN_BITS: usize = 56;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.uptime_sec), 32);
        w.write(sat_u(u64::from(self.health), 2), 2);
        w.write(sat_u(u64::from(self.mode), 3), 3);
        w.write(sat_u(u64::from(self.sub_mode), 3), 3);
        w.write(u64::from(self.vendor_specific_status_code), 16);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            uptime_sec: r.read(32)? as u32,
            health: r.read(2)? as u8,
            mode: r.read(3)? as u8,
            sub_mode: r.read(3)? as u8,
            vendor_specific_status_code: r.read(16)? as u16,
        })
    }
}

impl DsdlType for NodeStatus {
    const NAME: &'static str = "uavcan.protocol.NodeStatus";
    const ID: u16 = 341;
    const SIGNATURE: u64 = 0x0F08_68D0_C1A7_C6F1;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        DsdlField::write(self, w, tao);
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        <Self as DsdlField>::read(r, tao)
    }
}

/// `uavcan.protocol.SoftwareVersion`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SoftwareVersion {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
    /// Which of the optional fields are set (1: VCS commit, 2: image CRC).
    pub optional_field_flags: u8,
    /// VCS commit.
    pub vcs_commit: u32,
    /// Image CRC-64-WE.
    pub image_crc: u64,
}

impl DsdlField for SoftwareVersion {
    const MIN_BITS: usize = 120;
    fn write(&self, w: &mut BitWriter, _tao: bool) {
        w.write(u64::from(self.major), 8);
        w.write(u64::from(self.minor), 8);
        w.write(u64::from(self.optional_field_flags), 8);
        w.write(u64::from(self.vcs_commit), 32);
        w.write(self.image_crc, 64);
    }
    fn read(r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            major: r.read(8)? as u8,
            minor: r.read(8)? as u8,
            optional_field_flags: r.read(8)? as u8,
            vcs_commit: r.read(32)? as u32,
            image_crc: r.read(64)?,
        })
    }
}

/// `uavcan.protocol.HardwareVersion`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HardwareVersion {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
    /// Unique ID (16 bytes; zeros if unknown).
    pub unique_id: [u8; 16],
    /// Certificate of authenticity.
    pub certificate_of_authenticity: BoundedVec<u8, 255>,
}

impl DsdlField for HardwareVersion {
    const MIN_BITS: usize = 152;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        w.write(u64::from(self.major), 8);
        w.write(u64::from(self.minor), 8);
        for b in self.unique_id {
            w.write(u64::from(b), 8);
        }
        super::write_array(w, &self.certificate_of_authenticity, tao, 8, |w, b, _| {
            w.write(u64::from(*b), 8);
        });
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        let major = r.read(8)? as u8;
        let minor = r.read(8)? as u8;
        let mut unique_id = [0; 16];
        for b in &mut unique_id {
            *b = r.read(8)? as u8;
        }
        let certificate_of_authenticity =
            super::read_array(r, tao, 8, "certificate_of_authenticity", |r, _| {
                Ok(r.read(8)? as u8)
            })?;
        Ok(Self {
            major,
            minor,
            unique_id,
            certificate_of_authenticity,
        })
    }
}

/// `uavcan.protocol.GetNodeInfo` (service 1), request: empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GetNodeInfoRequest {}

/// `uavcan.protocol.GetNodeInfo` (service 1), response.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GetNodeInfoResponse {
    /// The node's current status.
    pub status: NodeStatus,
    /// Software version.
    pub software_version: SoftwareVersion,
    /// Hardware version.
    pub hardware_version: HardwareVersion,
    /// Node name, reverse-domain style (at most 80 bytes).
    pub name: BoundedText<80>,
}

/// The data type ID and signature of `uavcan.protocol.GetNodeInfo`.
const GET_NODE_INFO: (&str, u16, u64) = ("uavcan.protocol.GetNodeInfo", 1, 0xEE46_8A81_21C4_6A9E);

impl DsdlType for GetNodeInfoRequest {
    const NAME: &'static str = GET_NODE_INFO.0;
    const ID: u16 = GET_NODE_INFO.1;
    const SIGNATURE: u64 = GET_NODE_INFO.2;
    fn write(&self, _w: &mut BitWriter, _tao: bool) {}
    fn read(_r: &mut BitReader<'_>, _tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {})
    }
}

impl DsdlType for GetNodeInfoResponse {
    const NAME: &'static str = GET_NODE_INFO.0;
    const ID: u16 = GET_NODE_INFO.1;
    const SIGNATURE: u64 = GET_NODE_INFO.2;
    fn write(&self, w: &mut BitWriter, tao: bool) {
        DsdlField::write(&self.status, w, false);
        self.software_version.write(w, false);
        self.hardware_version.write(w, false);
        super::write_array(w, &self.name.0, tao, 8, |w, b, _| w.write(u64::from(*b), 8));
    }
    fn read(r: &mut BitReader<'_>, tao: bool) -> Result<Self, DroneCanError> {
        Ok(Self {
            status: <NodeStatus as DsdlField>::read(r, false)?,
            software_version: SoftwareVersion::read(r, false)?,
            hardware_version: HardwareVersion::read(r, false)?,
            name: BoundedText(super::read_array(r, tao, 8, "name", |r, _| {
                Ok(r.read(8)? as u8)
            })?),
        })
    }
}

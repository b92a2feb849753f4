//! Bus-timing model: the exact worst-case length of a CAN frame in bit times, and from it the cycle
//! budget of modrob's cyclic layout ([`cycle_budget`], [`elastic_cycle_budget`]), counted per joint
//! (a module with J joints has J command slots and sends J feedback frames; an elastic joint sends
//! its motor-feedback frame besides on classic CAN, and one 16-byte
//! [`super::cyclic::ElasticFeedback`] frame instead of both on CAN FD).
//!
//! # Classic CAN (ISO 11898-1, Bosch CAN 2.0)
//!
//! Davis, Burns, Bril, Lukkien, *Controller Area Network (CAN) schedulability analysis: refuted,
//! revisited and revised*, Real-Time Systems 35 (2007), eq. (1): a frame with `s` data bytes takes
//!
//! ```text
//! C = (g + 8 s + 13 + ⌊(g + 8 s − 1) / 4⌋) τ_bit
//! ```
//!
//! where `g = 34` (11-bit identifier) or `g = 54` (29-bit) is the number of control bits subject to
//! bit stuffing (SOF, identifier, RTR/SRR/IDE/r0/r1, DLC, 15-bit CRC), `13` are the bits not subject
//! to stuffing (CRC delimiter, ACK slot, ACK delimiter, 7-bit EOF **and the 3-bit interframe
//! space**), and `⌊(g + 8s − 1)/4⌋` is the worst-case number of stuff bits (the first after 5 equal
//! bits, then one per 4 because each stuff bit starts the next run). This simplifies exactly to
//! `55 + 10 s` (11-bit) and `80 + 10 s` (29-bit): an 8-byte 11-bit frame is 135 bit times.
//!
//! # CAN FD (ISO 11898-1:2015)
//!
//! Field by field (11-bit identifier, FBFF; 29-bit, FEFF):
//!
//! | phase        | bits                                                                   |
//! |--------------|------------------------------------------------------------------------|
//! | arbitration  | SOF 1, ID 11, RRS 1, IDE 1, FDF 1, res 1, BRS 1 = **17** (FEFF: SOF 1, base ID 11, SRR 1, IDE 1, ID ext 18, RRS 1, FDF 1, res 1, BRS 1 = **36**) |
//! | data         | ESI 1, DLC 4, data 8·s, stuff count 4 (3 Gray-coded + parity), CRC 17 (s ≤ 16) or 21 (s > 16), fixed stuff bits 6 (CRC-17) or 7 (CRC-21) |
//! | arbitration  | CRC delimiter 1, ACK 1, ACK delimiter 1, EOF 7, IFS 3 = **13**          |
//!
//! Dynamic bit stuffing applies from SOF to the end of the data field (ISO 11898-1:2015 §10.5); the
//! stuff count and CRC carry *fixed* stuff bits instead: one before the stuff count and one after
//! every 4 further bits of the `4 + CRC` bits, i.e. `1 + ⌊(4 + CRC − 1)/4⌋` = 6 for CRC-17 and 7
//! for CRC-21.
//!
//! **Worst-case stuffing assumption.** With `A` stuffed arbitration-phase bits (17 or 36) and `D`
//! stuffed data-phase bits (`5 + 8 s`), the dynamically stuffed region of `A + D` bits holds at most
//! `⌊(A + D − 1)/4⌋` stuff bits (the bound of Davis et al. applied to the FD stuffed region). Because a
//! nominal bit is longer than a data bit we charge as many of them as possible to the arbitration
//! phase: `⌊(A − 1)/4⌋` there, the remainder in the data phase. We count the BRS bit and the CRC
//! delimiter entirely at the nominal rate (the controller switches at their sample points), which
//! over-estimates by less than one nominal bit per frame. The result is an upper bound on the
//! frame time for every bit pattern; it is what the cycle budget uses.
//!
//! Payload lengths are the DLC sizes 0–8, 12, 16, 20, 24, 32, 48, 64 bytes.

use super::cyclic::MAX_JOINTS;

/// Identifier format of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdFormat {
    /// 11-bit base identifier (CBFF / FBFF). modrob uses only this.
    Base11,
    /// 29-bit extended identifier (CEFF / FEFF).
    Extended29,
}

/// Why a frame length or budget could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimingError {
    /// Classic CAN carries at most 8 data bytes.
    ClassicPayloadTooLong { len: usize },
    /// Not one of the CAN FD payload sizes 0–8, 12, 16, 20, 24, 32, 48, 64.
    InvalidFdPayload { len: usize },
    /// Joint count outside `1..=MAX_JOINTS`.
    Joints { joints: usize },
    /// More elastic joints than joints.
    ElasticJoints { elastic: usize, joints: usize },
    /// Bit rate is zero.
    Bitrate,
    /// Load factor not in (0, 1].
    Load,
}

impl core::fmt::Display for TimingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TimingError::ClassicPayloadTooLong { len } => write!(f, "classic CAN payload of {len} bytes (at most 8)"),
            TimingError::InvalidFdPayload { len } => {
                write!(f, "{len} bytes is not a CAN FD payload size (0-8, 12, 16, 20, 24, 32, 48, 64)")
            }
            TimingError::Joints { joints } => {
                write!(f, "{joints} joints: one cycle commands 1 to {MAX_JOINTS} joints")
            }
            TimingError::ElasticJoints { elastic, joints } => {
                write!(f, "{elastic} elastic joints among {joints} joints: at most {joints}")
            }
            TimingError::Bitrate => write!(f, "bit rate must be greater than 0 bit/s"),
            TimingError::Load => write!(f, "load factor must be in (0, 1]"),
        }
    }
}

/// CAN FD payload sizes indexed by DLC (ISO 11898-1:2015 Tab. 5).
pub const FD_PAYLOAD_SIZES: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// DLC of a CAN FD payload of exactly `len` bytes, `None` if `len` is not a valid size.
pub fn fd_dlc(len: usize) -> Option<u8> {
    FD_PAYLOAD_SIZES.iter().position(|&s| s as usize == len).map(|p| p as u8)
}

/// Smallest CAN FD payload size that holds `len` bytes (the frame is padded), `None` above 64.
pub fn fd_padded_len(len: usize) -> Option<usize> {
    FD_PAYLOAD_SIZES.iter().map(|&s| s as usize).find(|&s| s >= len)
}

/// Worst-case length of a classic CAN data frame with `len` data bytes, bit times, interframe
/// space included (Davis et al. 2007 eq. 1: `55 + 10 s` for 11-bit, `80 + 10 s` for 29-bit ids).
pub fn classic_frame_bits(id: IdFormat, len: usize) -> Result<u32, TimingError> {
    if len > 8 {
        return Err(TimingError::ClassicPayloadTooLong { len });
    }
    let g = match id {
        IdFormat::Base11 => 34,
        IdFormat::Extended29 => 54,
    };
    let stuffed = g + 8 * len as u32;
    Ok(stuffed + 13 + (stuffed - 1) / 4)
}

/// Length of a classic CAN data frame with no stuff bits at all, bit times (the best case:
/// `47 + 8 s` for 11-bit ids), interframe space included.
pub fn classic_frame_bits_unstuffed(id: IdFormat, len: usize) -> Result<u32, TimingError> {
    classic_frame_bits(id, len).map(|worst| {
        let g = if id == IdFormat::Base11 { 34 } else { 54 };
        worst - (g + 8 * len as u32 - 1) / 4
    })
}

/// Worst-case length of a CAN FD frame split into the bits sent at the nominal rate and at the
/// data rate (see the module doc for the stuffing assumption).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FdFrameBits {
    /// Bits at the nominal (arbitration) bit rate, stuff bits and interframe space included.
    pub nominal: u32,
    /// Bits at the data bit rate, stuff bits, stuff count and fixed stuff bits included (0 when the
    /// frame is sent without bit-rate switch: then they are all in `nominal`).
    pub data: u32,
}

impl FdFrameBits {
    /// Total bits, both phases.
    pub fn total(&self) -> u32 {
        self.nominal + self.data
    }
    /// Duration of the frame, ns, at `nominal_bps` and `data_bps` bit/s (both > 0).
    pub fn duration_ns(&self, nominal_bps: u32, data_bps: u32) -> f64 {
        self.nominal as f64 * 1e9 / nominal_bps as f64 + self.data as f64 * 1e9 / data_bps as f64
    }
}

/// Worst-case bit lengths of a CAN FD frame with a payload of `len` bytes (a valid DLC size), with
/// bit-rate switch if `brs` (ISO 11898-1:2015, see module doc).
pub fn fd_frame_bits(id: IdFormat, len: usize, brs: bool) -> Result<FdFrameBits, TimingError> {
    if fd_dlc(len).is_none() {
        return Err(TimingError::InvalidFdPayload { len });
    }
    let arb: u32 = match id {
        IdFormat::Base11 => 17,
        IdFormat::Extended29 => 36,
    };
    let data_stuffed = 1 + 4 + 8 * len as u32; // ESI, DLC, data
    let (crc, fixed_stuff) = if len <= 16 { (17, 6) } else { (21, 7) };
    let stuff_total = (arb + data_stuffed - 1) / 4;
    let stuff_arb = (arb - 1) / 4;
    let stuff_data = stuff_total - stuff_arb;
    let nominal = arb + stuff_arb + 13;
    let data = data_stuffed + stuff_data + 4 + crc + fixed_stuff;
    Ok(if brs { FdFrameBits { nominal, data } } else { FdFrameBits { nominal: nominal + data, data: 0 } })
}

/// The physical layer a budget is computed for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bus {
    /// Classic CAN at `bitrate` bit/s.
    Classic { bitrate: u32 },
    /// CAN FD with bit-rate switch: arbitration at `nominal` bit/s, data phase at `data` bit/s.
    Fd { nominal: u32, data: u32 },
}

/// The cycle budget of modrob's cyclic layout for `joints` joints on the bus, however they are
/// spread over modules (a two-axis module counts twice, a link module not at all).
///
/// One cycle = one SYNC ([`super::cyclic::SYNC_LEN`] bytes) + the command frames (classic: ⌈N/4⌉
/// frames of up to 4 joints × 2 bytes; FD: one frame with all joints, padded to a DLC size) + one
/// feedback frame of [`super::cyclic::FEEDBACK_LEN`] bytes per rigid joint + per elastic joint,
/// on classic CAN that feedback frame and a motor-feedback frame of as many bytes
/// ([`super::cyclic::MotorFeedback`]), on CAN FD one frame of
/// [`super::cyclic::ELASTIC_FEEDBACK_LEN`] = 16 bytes ([`super::cyclic::ElasticFeedback`], CRC-17);
/// all 11-bit identifiers, worst-case stuffing. Acyclic traffic (heartbeats, emergencies, record transfer) is what the
/// `1 − load` margin is for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleBudget {
    /// Number of joints N.
    pub joints: usize,
    /// Of those, the elastic joints E (each sends a motor-feedback frame on classic CAN, a 16-byte
    /// feedback frame instead of the 8-byte one on CAN FD).
    pub elastic_joints: usize,
    /// Frames per cycle: 1 SYNC + command frames + N feedback frames (one per joint) + on classic
    /// CAN E motor-feedback frames.
    pub frames_per_cycle: usize,
    /// Worst-case bits per cycle, both phases (FD: nominal + data bits).
    pub bits_per_cycle: u32,
    /// Of `bits_per_cycle`, bits at the data rate (0 on classic CAN).
    pub data_phase_bits: u32,
    /// Worst-case bus occupation of one cycle, µs.
    pub bus_time_us: f64,
    /// Shortest cycle period that keeps the bus load at or below `load`: `bus_time_us / load`, µs.
    pub cycle_us: f64,
    /// `1e6 / cycle_us`, Hz.
    pub max_rate_hz: f64,
}

/// Worst-case bus time of the command frames of one cycle for `joints` joints on `bus`, µs:
/// ⌈N/4⌉ classic 8-byte frames, or one FD frame of all set-points padded to a DLC size (the
/// command part of [`CycleBudget`]). The coordinator keeps this much of every period free after
/// its feedback deadline.
pub fn command_time_us(joints: usize, bus: Bus) -> Result<f64, TimingError> {
    use super::cyclic::JOINTS_PER_CLASSIC_COMMAND as PER;
    if joints == 0 || joints > MAX_JOINTS {
        return Err(TimingError::Joints { joints });
    }
    match bus {
        Bus::Classic { bitrate: 0 } | Bus::Fd { nominal: 0, .. } | Bus::Fd { data: 0, .. } => Err(TimingError::Bitrate),
        Bus::Classic { bitrate } => {
            let bits = joints.div_ceil(PER) as u32 * classic_frame_bits(IdFormat::Base11, 2 * PER)?;
            Ok(bits as f64 * 1e6 / bitrate as f64)
        }
        Bus::Fd { nominal, data } => {
            let len = fd_padded_len(2 * joints).ok_or(TimingError::Joints { joints })?;
            Ok(fd_frame_bits(IdFormat::Base11, len, true)?.duration_ns(nominal, data) / 1e3)
        }
    }
}

/// Computes the [`CycleBudget`] of `joints` rigid joints on `bus` at bus-load factor `load` ∈
/// (0, 1]: [`elastic_cycle_budget`] without elastic joints.
pub fn cycle_budget(joints: usize, bus: Bus, load: f64) -> Result<CycleBudget, TimingError> {
    elastic_cycle_budget(joints, 0, bus, load)
}

/// Computes the [`CycleBudget`] of `joints` joints of which `elastic` are elastic (classic CAN:
/// each adds its 8-byte motor-feedback frame to the cycle; CAN FD: each sends one 16-byte frame
/// instead of its 8-byte feedback frame) on `bus` at bus-load factor `load` ∈ (0, 1].
pub fn elastic_cycle_budget(joints: usize, elastic: usize, bus: Bus, load: f64) -> Result<CycleBudget, TimingError> {
    use super::cyclic::{ELASTIC_FEEDBACK_LEN, FEEDBACK_LEN, JOINTS_PER_CLASSIC_COMMAND, SYNC_LEN};
    if joints == 0 || joints > MAX_JOINTS {
        return Err(TimingError::Joints { joints });
    }
    if elastic > joints {
        return Err(TimingError::ElasticJoints { elastic, joints });
    }
    // Classic feedback frames: one per joint, one more per elastic joint (same length).
    let feedback_frames = joints + elastic;
    // `!(x > 0)` also rejects NaN.
    if !(load > 0.0 && load <= 1.0) {
        return Err(TimingError::Load);
    }
    let per = JOINTS_PER_CLASSIC_COMMAND;
    let (frames, bits, data_bits, bus_ns) = match bus {
        Bus::Classic { bitrate } => {
            if bitrate == 0 {
                return Err(TimingError::Bitrate);
            }
            let mut bits = classic_frame_bits(IdFormat::Base11, SYNC_LEN)?;
            let mut frames = 1;
            // One 8-byte command frame per 4 joints (the last one padded, see ClassicCommand).
            let commands = joints.div_ceil(per);
            bits += commands as u32 * classic_frame_bits(IdFormat::Base11, 2 * per)?;
            frames += commands;
            bits += feedback_frames as u32 * classic_frame_bits(IdFormat::Base11, FEEDBACK_LEN)?;
            frames += feedback_frames;
            (frames, bits, 0, bits as f64 * 1e9 / bitrate as f64)
        }
        Bus::Fd { nominal, data } => {
            if nominal == 0 || data == 0 {
                return Err(TimingError::Bitrate);
            }
            let cmd_len = fd_padded_len(2 * joints).ok_or(TimingError::Joints { joints })?;
            let sync = fd_frame_bits(IdFormat::Base11, SYNC_LEN, true)?;
            let cmd = fd_frame_bits(IdFormat::Base11, cmd_len, true)?;
            // One frame per joint: 8 bytes rigid, 16 bytes elastic (link and motor side).
            let fb = fd_frame_bits(IdFormat::Base11, FEEDBACK_LEN, true)?;
            let efb = fd_frame_bits(IdFormat::Base11, ELASTIC_FEEDBACK_LEN, true)?;
            let (r, e) = ((joints - elastic) as u32, elastic as u32);
            let total = FdFrameBits {
                nominal: sync.nominal + cmd.nominal + r * fb.nominal + e * efb.nominal,
                data: sync.data + cmd.data + r * fb.data + e * efb.data,
            };
            (2 + joints, total.total(), total.data, total.duration_ns(nominal, data))
        }
    };
    let bus_time_us = bus_ns / 1e3;
    let cycle_us = bus_time_us / load;
    Ok(CycleBudget {
        joints,
        elastic_joints: elastic,
        frames_per_cycle: frames,
        bits_per_cycle: bits,
        data_phase_bits: data_bits,
        bus_time_us,
        cycle_us,
        max_rate_hz: 1e6 / cycle_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    // Hand counts, ISO 11898-1:2015, worst-case stuffing as the module doc states: in a region of
    // n dynamically stuffed bits at most ⌊(n − 1)/4⌋ stuff bits (the first after 5 equal bits, then
    // one per 4 because each stuff bit starts the next run). Trailer, never stuffed: CRC delimiter
    // 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + IFS 3 = 13 bits.

    #[test]
    fn classic_frame_lengths_match_a_hand_count() {
        // CBFF, 8 bytes: SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 64 + CRC 15 = 98
        // stuffed bits; stuff ⌊97/4⌋ = 24; + trailer 13 → 98 + 24 + 13 = 135.
        assert_eq!(classic_frame_bits(IdFormat::Base11, 8), Ok(135));
        // CBFF, 0 bytes: 1 + 11 + 1 + 1 + 1 + 4 + 15 = 34 stuffed; stuff ⌊33/4⌋ = 8 → 34 + 8 + 13 = 55.
        assert_eq!(classic_frame_bits(IdFormat::Base11, 0), Ok(55));
        // CBFF, 3 bytes: 34 + 24 = 58 stuffed; stuff ⌊57/4⌋ = 14 → 58 + 14 + 13 = 85.
        assert_eq!(classic_frame_bits(IdFormat::Base11, 3), Ok(85));
        // CEFF, 8 bytes: SOF 1 + base ID 11 + SRR 1 + IDE 1 + ID ext 18 + RTR 1 + r1 1 + r0 1 + DLC 4
        // + data 64 + CRC 15 = 118 stuffed; stuff ⌊117/4⌋ = 29 → 118 + 29 + 13 = 160.
        assert_eq!(classic_frame_bits(IdFormat::Extended29, 8), Ok(160));
        // CEFF, 0 bytes: 54 stuffed; stuff ⌊53/4⌋ = 13 → 54 + 13 + 13 = 80.
        assert_eq!(classic_frame_bits(IdFormat::Extended29, 0), Ok(80));
        // Davis et al. simplify the worst case to 55 + 10 s (11-bit) and 80 + 10 s (29-bit).
        for s in 0..=8u32 {
            assert_eq!(classic_frame_bits(IdFormat::Base11, s as usize), Ok(55 + 10 * s));
            assert_eq!(classic_frame_bits(IdFormat::Extended29, s as usize), Ok(80 + 10 * s));
        }
        // No stuff bits at all, CBFF 8 bytes: 98 + 13 = 111.
        assert_eq!(classic_frame_bits_unstuffed(IdFormat::Base11, 8), Ok(111));
        // CEFF 0 bytes: 54 + 13 = 67.
        assert_eq!(classic_frame_bits_unstuffed(IdFormat::Extended29, 0), Ok(67));
        assert_eq!(classic_frame_bits(IdFormat::Base11, 9), Err(TimingError::ClassicPayloadTooLong { len: 9 }));
    }

    #[test]
    fn fd_frame_lengths_match_a_hand_count_per_iso_11898_1_2015() {
        // FBFF arbitration phase: SOF 1 + ID 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1 = 17 stuffed
        // bits, of which at most ⌊16/4⌋ = 4 stuff bits (after bits 5, 9, 13, 17), all charged at the
        // nominal rate; with the trailer 13: nominal = 17 + 4 + 13 = 34 for every payload size.
        // Data phase: ESI 1 + DLC 4 + data 8 s stuffed; stuff bits = ⌊(17 + 5 + 8 s − 1)/4⌋ − 4.
        // CRC field with fixed stuff bits (FSB) before the stuff count and after every 4th bit:
        //   s ≤ 16: stuff count 4 + CRC-17 17 + FSB 6 (before bits 1, 5, 9, 13, 17, 21 of 21) = 27,
        //   s > 16: stuff count 4 + CRC-21 21 + FSB 7 (before bits 1, 5, ..., 25 of 25)     = 32.
        let fd = |len| fd_frame_bits(IdFormat::Base11, len, true).unwrap();
        // 0 B: data 5 stuffed; ⌊21/4⌋ − 4 = 1 stuff bit; 5 + 1 + 27 = 33.
        assert_eq!(fd(0), FdFrameBits { nominal: 34, data: 33 });
        // 8 B: data 5 + 64 = 69; ⌊85/4⌋ − 4 = 17; 69 + 17 + 27 = 113.
        assert_eq!(fd(8), FdFrameBits { nominal: 34, data: 113 });
        // 12 B: data 5 + 96 = 101; ⌊117/4⌋ − 4 = 25; 101 + 25 + 27 = 153.
        assert_eq!(fd(12), FdFrameBits { nominal: 34, data: 153 });
        // 16 B (last CRC-17 size): 5 + 128 = 133; ⌊149/4⌋ − 4 = 33; 133 + 33 + 27 = 193.
        assert_eq!(fd(16), FdFrameBits { nominal: 34, data: 193 });
        // 20 B (first CRC-21 size): 5 + 160 = 165; ⌊181/4⌋ − 4 = 41; 165 + 41 + 32 = 238.
        assert_eq!(fd(20), FdFrameBits { nominal: 34, data: 238 });
        // 64 B: 5 + 512 = 517; ⌊533/4⌋ − 4 = 129; 517 + 129 + 32 = 678.
        assert_eq!(fd(64), FdFrameBits { nominal: 34, data: 678 });
        // Without BRS every bit is at the nominal rate: 12 B 34 + 153 = 187, 64 B 34 + 678 = 712.
        let nb = |len| fd_frame_bits(IdFormat::Base11, len, false).unwrap();
        assert_eq!(nb(12), FdFrameBits { nominal: 187, data: 0 });
        assert_eq!(nb(16), FdFrameBits { nominal: 227, data: 0 });
        assert_eq!(nb(64), FdFrameBits { nominal: 712, data: 0 });
        // At 1 / 5 Mbit/s: 12 B 34 × 1000 ns + 153 × 200 ns = 64 600 ns; 64 B 34 000 + 135 600 = 169 600 ns.
        assert_eq!(fd(12).duration_ns(1_000_000, 5_000_000), 64_600.0);
        assert_eq!(fd(64).duration_ns(1_000_000, 5_000_000), 169_600.0);
        assert_eq!(nb(64).duration_ns(1_000_000, 5_000_000), 712_000.0);
        // FEFF: SOF 1 + base ID 11 + SRR 1 + IDE 1 + ID ext 18 + RRS 1 + FDF 1 + res 1 + BRS 1 = 36,
        // ⌊35/4⌋ = 8 stuff bits → nominal 36 + 8 + 13 = 57. 0 B: region 36 + 5 = 41 → ⌊40/4⌋ − 8 = 2,
        // data 5 + 2 + 27 = 34.
        assert_eq!(fd_frame_bits(IdFormat::Extended29, 0, true), Ok(FdFrameBits { nominal: 57, data: 34 }));
        assert_eq!(fd_frame_bits(IdFormat::Base11, 9, true), Err(TimingError::InvalidFdPayload { len: 9 }));
    }

    #[test]
    fn fd_frame_is_never_shorter_than_its_unstuffed_fields() {
        // Independent lower bound: the fixed fields alone, no dynamic stuff bits.
        for &s in FD_PAYLOAD_SIZES.iter() {
            let s = s as u32;
            let crc = if s <= 16 { 17 + 6 } else { 21 + 7 };
            let bits = fd_frame_bits(IdFormat::Base11, s as usize, true).unwrap();
            assert!(bits.nominal >= 17 + 13);
            assert!(bits.data >= 5 + 8 * s + 4 + crc);
            // Worst case adds at most one stuff bit per 4 stuffed bits.
            assert!(bits.total() <= 30 + 5 + 8 * s + 4 + crc + (22 + 8 * s) / 4);
        }
    }

    #[test]
    fn fd_dlc_sizes() {
        assert_eq!(fd_dlc(12), Some(9));
        assert_eq!(fd_dlc(64), Some(15));
        assert_eq!(fd_dlc(13), None);
        assert_eq!(fd_padded_len(13), Some(16));
        assert_eq!(fd_padded_len(49), Some(64));
        assert_eq!(fd_padded_len(65), None);
    }

    #[test]
    fn classic_budget_for_six_joints_meets_650_hz_at_75_percent() {
        // Six joints: six one-joint modules, or the three two-axis modules of the lwa4p catalog.
        let b = cycle_budget(6, Bus::Classic { bitrate: 1_000_000 }, 0.75).unwrap();
        // SYNC (1 B) 65 + commands 4 joints (8 B) 135 + 2 joints (padded to 8 B) 135 + 6 ×
        // feedback (8 B) 135.
        assert_eq!(b.frames_per_cycle, 1 + 2 + 6);
        assert_eq!(b.bits_per_cycle, 65 + 135 + 135 + 6 * 135);
        assert!((b.cycle_us - 1145.0 / 0.75).abs() < 1e-9);
        assert!(b.max_rate_hz >= 650.0, "{}", b.max_rate_hz);
        // The thesis's layout (one command + one feedback frame per joint, 8 B each) gives ~617 Hz
        // at 100 % load on the same bus — our packing must beat it at 75 %.
        let thesis_hz = 1e6 / (12.0 * 135.0);
        assert!(b.max_rate_hz > thesis_hz);
    }

    #[test]
    fn fd_budget_for_six_joints_meets_1500_hz_at_75_percent() {
        let b = cycle_budget(6, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }, 0.75).unwrap();
        assert_eq!(b.frames_per_cycle, 1 + 1 + 6);
        // Hand count (see `fd_frame_lengths_match_a_hand_count_per_iso_11898_1_2015`), nominal + data:
        // SYNC 1 B 34 + 43 (5 + 8 stuffed, ⌊29/4⌋ − 4 = 3 stuff, 27 CRC field); command 12 B 34 + 153;
        // 6 × feedback 8 B 34 + 113 → 8 × 34 = 272 nominal, 43 + 153 + 6 × 113 = 874 data bits;
        // 272 µs + 874 × 0.2 µs = 446.8 µs, / 0.75 = 595.73 µs → 1678.6 Hz.
        assert_eq!((b.bits_per_cycle, b.data_phase_bits), (272 + 874, 874));
        assert!((b.bus_time_us - 446.8).abs() < 1e-9, "{}", b.bus_time_us);
        assert!((b.max_rate_hz - 0.75e6 / 446.8).abs() < 1e-6, "{}", b.max_rate_hz);
        assert!(b.max_rate_hz >= 1500.0, "{}", b.max_rate_hz);
        // The per-frame nominal-rate overhead (8 frames × 34 bit at 1 Mbit/s) bounds the rate.
        assert!(b.max_rate_hz < 0.75e6 / (8.0 * 34.0));
    }

    #[test]
    fn command_time_is_the_command_part_of_the_hand_counted_budgets() {
        // The hand counts above: classic 6 joints = 2 × 135 bits at 1 Mbit/s; FD 6 joints = one
        // 12-byte frame, 34 nominal + 153 data bits at 1 / 5 Mbit/s.
        let classic = command_time_us(6, Bus::Classic { bitrate: 1_000_000 }).unwrap();
        assert!((classic - 270.0).abs() < 1e-9, "{classic}");
        let fd = command_time_us(6, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }).unwrap();
        assert!((fd - (34.0 + 153.0 * 0.2)).abs() < 1e-9, "{fd}");
        assert_eq!(command_time_us(0, Bus::Classic { bitrate: 1_000_000 }), Err(TimingError::Joints { joints: 0 }));
        assert_eq!(command_time_us(3, Bus::Fd { nominal: 0, data: 5_000_000 }), Err(TimingError::Bitrate));
    }

    #[test]
    fn budget_rate_falls_as_joints_grow_and_scales_with_load() {
        let bus = Bus::Classic { bitrate: 1_000_000 };
        let mut last = f64::INFINITY;
        for n in 1..=MAX_JOINTS {
            let b = cycle_budget(n, bus, 1.0).unwrap();
            assert!(b.max_rate_hz < last);
            last = b.max_rate_hz;
            let half = cycle_budget(n, bus, 0.5).unwrap();
            assert!((half.max_rate_hz * 2.0 - b.max_rate_hz).abs() < 1e-6);
        }
    }

    #[test]
    fn budget_counts_one_feedback_frame_and_one_command_slot_per_joint() {
        // 8 joints (e.g. four two-axis modules): 2 full classic command frames, 8 feedback frames.
        let b = cycle_budget(8, Bus::Classic { bitrate: 1_000_000 }, 1.0).unwrap();
        assert_eq!(b.frames_per_cycle, 1 + 2 + 8);
        assert_eq!(b.bits_per_cycle, 65 + 2 * 135 + 8 * 135);
        let fd = cycle_budget(8, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }, 1.0).unwrap();
        assert_eq!(fd.frames_per_cycle, 1 + 1 + 8);
        // SYNC 1 B 77 bits + command 16 B (8 × 2 B) 34 + 193 = 227 + 8 × feedback 8 B 147 = 1480.
        assert_eq!(fd.bits_per_cycle, 77 + 227 + 8 * 147);
        assert_eq!(fd.data_phase_bits, 43 + 193 + 8 * 113);
        // 9 joints need 18 B: padded to the 20-byte size, CRC-21: 34 + 238 = 272 bits.
        let fd9 = cycle_budget(9, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }, 1.0).unwrap();
        assert_eq!(fd9.bits_per_cycle, 77 + 272 + 9 * 147);
    }

    #[test]
    fn budget_counts_one_motor_feedback_frame_per_elastic_joint() {
        let classic = Bus::Classic { bitrate: 1_000_000 };
        let fd = Bus::Fd { nominal: 1_000_000, data: 5_000_000 };
        // Six joints, two elastic (e.g. tum2r's joints in a six-joint arm): 2 more 8-byte frames.
        let b = elastic_cycle_budget(6, 2, classic, 1.0).unwrap();
        assert_eq!((b.joints, b.elastic_joints), (6, 2));
        assert_eq!(b.frames_per_cycle, 1 + 2 + 6 + 2);
        assert_eq!(b.bits_per_cycle, 65 + 135 + 135 + 8 * 135);
        // CAN FD: no extra frame; the two elastic joints' feedback frames are 16 bytes (34 + 193
        // bits, see `fd_frame_lengths_match_a_hand_count_per_iso_11898_1_2015`) instead of 8
        // (34 + 113): as `fd_budget_for_six_joints_meets_1500_hz_at_75_percent` plus 2 × 80 data
        // bits.
        let f = elastic_cycle_budget(6, 2, fd, 1.0).unwrap();
        assert_eq!(f.frames_per_cycle, 1 + 1 + 6);
        assert_eq!((f.bits_per_cycle, f.data_phase_bits), (272 + 874 + 2 * 80, 874 + 2 * 80));
        assert!((f.bus_time_us - (446.8 + 2.0 * 80.0 * 0.2)).abs() < 1e-9, "{}", f.bus_time_us);
        // No elastic joint: exactly the rigid budget; all elastic: twice the feedback.
        assert_eq!(elastic_cycle_budget(6, 0, classic, 0.75), cycle_budget(6, classic, 0.75));
        let all = elastic_cycle_budget(6, 6, classic, 1.0).unwrap();
        assert_eq!(all.bits_per_cycle, 65 + 135 + 135 + 12 * 135);
        assert!(all.max_rate_hz < b.max_rate_hz && b.max_rate_hz < cycle_budget(6, classic, 1.0).unwrap().max_rate_hz);
        assert_eq!(elastic_cycle_budget(6, 7, classic, 1.0), Err(TimingError::ElasticJoints { elastic: 7, joints: 6 }));
        assert_eq!(elastic_cycle_budget(0, 0, classic, 1.0), Err(TimingError::Joints { joints: 0 }));
    }

    #[test]
    fn fd_budget_of_seven_elastic_joints_fits_1_khz_with_one_16_byte_frame_each() {
        // The mixed7 arm: 7 joints, all elastic, at 1 / 5 Mbit/s and 75 % load. SYNC 34 + 43,
        // command 14 B padded to 16 B 34 + 193, 7 × elastic feedback 16 B 34 + 193: nominal 9 × 34
        // = 306 bits, data 43 + 193 + 7 × 193 = 1587 bits → 306 + 317.4 = 623.4 µs.
        let fd = Bus::Fd { nominal: 1_000_000, data: 5_000_000 };
        let b = elastic_cycle_budget(7, 7, fd, 0.75).unwrap();
        assert_eq!(b.frames_per_cycle, 1 + 1 + 7);
        assert_eq!((b.bits_per_cycle, b.data_phase_bits), (306 + 1587, 1587));
        assert!((b.bus_time_us - 623.4).abs() < 1e-9, "{}", b.bus_time_us);
        assert!(b.max_rate_hz >= 1000.0, "{}", b.max_rate_hz);
        // Two 8-byte frames per elastic joint (the classic scheme on FD) would not fit 1 kHz:
        // 16 × (34 + 113) + SYNC + command = 907.6 µs.
        let two_frames = 34.0 + 43.0 * 0.2 + 34.0 + 193.0 * 0.2 + 14.0 * (34.0 + 113.0 * 0.2);
        assert!((two_frames - 907.6_f64).abs() < 1e-9 && 0.75e6 / two_frames < 1000.0);
        // Still below the rigid arm's rate, and each elastic joint costs the same 80 data bits.
        let rigid = cycle_budget(7, fd, 0.75).unwrap();
        assert!(b.max_rate_hz < rigid.max_rate_hz, "{} vs {}", b.max_rate_hz, rigid.max_rate_hz);
        let one = elastic_cycle_budget(7, 1, fd, 1.0).unwrap();
        assert!((one.bus_time_us - cycle_budget(7, fd, 1.0).unwrap().bus_time_us - 16.0).abs() < 1e-9);
    }

    #[test]
    fn budget_rejects_bad_arguments() {
        let bus = Bus::Classic { bitrate: 1_000_000 };
        assert_eq!(cycle_budget(0, bus, 0.75), Err(TimingError::Joints { joints: 0 }));
        assert_eq!(cycle_budget(MAX_JOINTS + 1, bus, 0.75), Err(TimingError::Joints { joints: MAX_JOINTS + 1 }));
        assert_eq!(cycle_budget(6, bus, 0.0), Err(TimingError::Load));
        assert_eq!(cycle_budget(6, bus, 1.01), Err(TimingError::Load));
        assert_eq!(cycle_budget(6, bus, f64::NAN), Err(TimingError::Load));
        assert_eq!(cycle_budget(6, Bus::Classic { bitrate: 0 }, 0.75), Err(TimingError::Bitrate));
        assert_eq!(cycle_budget(6, Bus::Fd { nominal: 1_000_000, data: 0 }, 0.75), Err(TimingError::Bitrate));
        assert!(cycle_budget(MAX_JOINTS, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }, 1.0).is_ok());
    }
}

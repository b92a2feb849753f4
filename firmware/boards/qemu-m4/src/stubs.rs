//! Stub peripherals of the QEMU board: a CAN port whose "wire" is two RAM queues the self-test
//! plays the host on, pins that are plain booleans, a clock the self-test advances, and a joint
//! that reports a settable position and remembers the last command.

use embedded_can::{ErrorKind, Frame, Id, StandardId};
use firmware::{Aux, Clock, JointIo, JointSample, SensorFault};
use protocol::heapless::Deque;

/// A classic CAN frame with an 11-bit identifier.
#[derive(Clone, Copy, Debug)]
pub struct BoardFrame {
    pub id: u16,
    pub len: u8,
    pub data: [u8; 8],
}

/// The board's controller model is classic CAN only.
impl firmware::FdFrame for BoardFrame {}

impl Frame for BoardFrame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            Id::Standard(s) if data.len() <= 8 => {
                let mut d = [0u8; 8];
                d[..data.len()].copy_from_slice(data);
                Some(BoardFrame { id: s.as_raw(), len: data.len() as u8, data: d })
            }
            _ => None,
        }
    }
    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }
    fn is_extended(&self) -> bool {
        false
    }
    fn is_remote_frame(&self) -> bool {
        false
    }
    fn id(&self) -> Id {
        Id::Standard(StandardId::new(self.id).unwrap_or(StandardId::ZERO))
    }
    fn dlc(&self) -> usize {
        self.len as usize
    }
    fn data(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// The looped-back CAN port: `to_node` is what the node receives, `from_node` what it sent.
pub struct StubCan {
    pub to_node: Deque<BoardFrame, 32>,
    pub from_node: Deque<BoardFrame, 48>,
}

impl StubCan {
    pub const fn new() -> Self {
        StubCan { to_node: Deque::new(), from_node: Deque::new() }
    }
}

impl embedded_can::nb::Can for StubCan {
    type Frame = BoardFrame;
    type Error = ErrorKind;
    fn transmit(&mut self, frame: &BoardFrame) -> nb::Result<Option<BoardFrame>, ErrorKind> {
        self.from_node.push_back(*frame).map(|_| None).map_err(|_| nb::Error::WouldBlock)
    }
    fn receive(&mut self) -> nb::Result<BoardFrame, ErrorKind> {
        self.to_node.pop_front().ok_or(nb::Error::WouldBlock)
    }
}

/// A pin that is a boolean (input: reads it; output: sets it).
pub struct StubPin(pub bool);

impl embedded_hal::digital::ErrorType for StubPin {
    type Error = core::convert::Infallible;
}
impl embedded_hal::digital::InputPin for StubPin {
    fn is_high(&mut self) -> Result<bool, Self::Error> {
        Ok(self.0)
    }
    fn is_low(&mut self) -> Result<bool, Self::Error> {
        Ok(!self.0)
    }
}
impl embedded_hal::digital::OutputPin for StubPin {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        self.0 = false;
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Self::Error> {
        self.0 = true;
        Ok(())
    }
}

/// A clock the self-test advances, µs.
pub struct StubClock(pub u64);

impl Clock for StubClock {
    fn now_us(&mut self) -> u64 {
        self.0
    }
}

/// A one-joint module's joint at a settable position; remembers the last command (N·m) and brake
/// (the node only addresses joint 0: the self-test record has one joint unit).
pub struct StubJoint {
    pub position: f32,
    pub velocity: f32,
    pub command: f32,
    pub brake: bool,
}

impl JointIo for StubJoint {
    fn sample(&mut self, _joint: u8) -> Result<JointSample, SensorFault> {
        Ok(JointSample { position: self.position, velocity: self.velocity, aux: Aux::None, motor: None })
    }
    fn command(&mut self, _joint: u8, value: f32) {
        self.command = value;
    }
    fn set_brake(&mut self, _joint: u8, engaged: bool) {
        self.brake = engaged;
    }
}

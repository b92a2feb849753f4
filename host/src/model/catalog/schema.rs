//! The TOML shapes of catalog and assembly files, as serde reads them (before any checking).

use super::angle::*;
use super::*;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CatalogToml {
    pub(super) name: String,
    #[serde(default)]
    pub(super) description: String,
    #[serde(default)]
    pub(super) modules: Vec<ModuleToml>,
    #[serde(default)]
    pub(super) assemblies: Vec<AssemblyToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ModuleToml {
    pub(super) type_id: u16,
    pub(super) name: String,
    #[serde(default)]
    pub(super) revision: u16,
    #[serde(default)]
    pub(super) description: String,
    pub(super) units: Vec<UnitToml>,
    #[serde(default)]
    pub(super) alt_outputs: Vec<LinkKinToml>,
}

// Deserialized once per file: the size difference of the variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub(super) enum UnitToml {
    Joint(JointToml),
    Link(LinkToml),
}

#[derive(Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum JointTypeToml {
    Revolute,
    Prismatic,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct JointToml {
    pub(super) joint_type: JointTypeToml,
    #[serde(default)]
    pub(super) proximal: PartToml,
    #[serde(default)]
    pub(super) delta_j: Angle,
    #[serde(default)]
    pub(super) distal: PartToml,
    #[serde(default)]
    pub(super) proximal_body: BodyToml,
    #[serde(default)]
    pub(super) distal_body: BodyToml,
    pub(super) drive: DriveToml,
    pub(super) limits: LimitsToml,
    pub(super) elastic: Option<ElasticToml>,
    pub(super) bounds: Option<JointBoundsToml>,
    /// Stop reaction (record version 2); absent = brake at once.
    pub(super) stop: Option<StopToml>,
}

/// `stop = { decelerate_ms, damping, hold = "brake" | "servo", kp, kd, time_ms }` of a joint
/// unit: [`protocol::StopReaction`]. `kp` and `time_ms` are required with `hold = "servo"` and
/// refused with `hold = "brake"`; `kd` defaults to 0. The values' ranges are checked by the
/// record validation.
#[derive(Clone, Copy, Deserialize)]
#[serde(try_from = "StopFields")]
pub(super) struct StopToml(pub(super) protocol::StopReaction<f64>);

#[derive(Clone, Copy, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
enum HoldKind {
    #[default]
    Brake,
    Servo,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StopFields {
    #[serde(default)]
    decelerate_ms: u16,
    #[serde(default)]
    damping: f64,
    #[serde(default)]
    hold: HoldKind,
    kp: Option<f64>,
    kd: Option<f64>,
    time_ms: Option<u16>,
}

impl TryFrom<StopFields> for StopToml {
    type Error = String;
    fn try_from(f: StopFields) -> Result<Self, String> {
        use protocol::Hold;
        let hold = match (f.hold, f.kp, f.kd, f.time_ms) {
            (HoldKind::Brake, None, None, None) => Hold::Brake,
            (HoldKind::Brake, ..) => {
                return Err("kp, kd and time_ms belong to hold = \"servo\" (a joint without brake)".into())
            }
            (HoldKind::Servo, Some(kp), kd, Some(time_ms)) => Hold::Servo { kp, kd: kd.unwrap_or(0.0), time_ms },
            (HoldKind::Servo, kp, _, time_ms) => {
                let missing = if kp.is_none() && time_ms.is_none() {
                    "kp and time_ms"
                } else if kp.is_none() {
                    "kp"
                } else {
                    "time_ms"
                };
                return Err(format!("hold = \"servo\" needs {missing}"));
            }
        };
        Ok(StopToml(protocol::StopReaction { decelerate_ms: f.decelerate_ms, damping: f.damping, hold }))
    }
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(default)]
pub(super) struct PartToml {
    pub(super) a: f64,
    pub(super) alpha: Angle,
    pub(super) p: f64,
    pub(super) n: f64,
    pub(super) delta: Angle,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(default)]
pub(super) struct LinkKinToml {
    pub(super) a: f64,
    pub(super) alpha: Angle,
    pub(super) p: f64,
    pub(super) n: f64,
    pub(super) delta_in: Angle,
    pub(super) delta_out: Angle,
}

#[derive(Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(super) enum About {
    #[default]
    Origin,
    Com,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(default)]
pub(super) struct BodyToml {
    pub(super) mass: f64,
    pub(super) com: [f64; 3],
    pub(super) inertia: [[f64; 3]; 3],
    pub(super) about: About,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct DriveToml {
    pub(super) gear_ratio: f64,
    pub(super) torque_constant: f64,
    #[serde(default)]
    pub(super) rotor_inertia: f64,
    #[serde(default)]
    pub(super) viscous: f64,
    #[serde(default)]
    pub(super) coulomb: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LimitsToml {
    pub(super) position_min: Angle,
    pub(super) position_max: Angle,
    pub(super) velocity_max: f64,
    pub(super) torque_max: f64,
    pub(super) current_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ElasticToml {
    pub(super) stiffness: f64,
    #[serde(default)]
    pub(super) link_damping: f64,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct BodyBoundsToml {
    pub(super) mass: Option<[f64; 2]>,
    pub(super) com: Option<[[f64; 2]; 3]>,
    pub(super) inertia: Option<[[[f64; 2]; 3]; 3]>,
    #[serde(default)]
    pub(super) about: About,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct DriveBoundsToml {
    pub(super) viscous: Option<[f64; 2]>,
    pub(super) coulomb: Option<[f64; 2]>,
    pub(super) rotor_inertia: Option<[f64; 2]>,
}

#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields)]
#[serde(default)]
pub(super) struct JointBoundsToml {
    pub(super) proximal_body: BodyBoundsToml,
    pub(super) distal_body: BodyBoundsToml,
    pub(super) drive: DriveBoundsToml,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LinkToml {
    #[serde(default)]
    pub(super) kinematics: LinkKinToml,
    #[serde(default)]
    pub(super) body: BodyToml,
    pub(super) bounds: Option<BodyBoundsToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct AssemblyToml {
    pub(super) name: String,
    #[serde(default)]
    pub(super) description: String,
    pub(super) modules: Vec<EntryToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct EntryToml {
    #[serde(rename = "type")]
    pub(super) module_type: String,
    pub(super) serial: u32,
    #[serde(default)]
    pub(super) connector: usize,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct AssemblyFileToml {
    pub(super) name: Option<String>,
    pub(super) catalog: String,
    #[serde(default)]
    pub(super) description: String,
    pub(super) modules: Vec<EntryToml>,
}

//! `modrob bus-budget`: the worst-case cycle budget of the cyclic CAN layout
//! (`protocol::can::timing::elastic_cycle_budget`).
use super::CmdResult;
use protocol::can::ids::MAX_NODES;
use protocol::can::timing::{elastic_cycle_budget, Bus, CycleBudget};
use protocol::MAX_UNITS;
use std::process::ExitCode;

/// Compute the highest cycle rate of the joints of N modules on classic CAN or CAN FD: one SYNC,
/// the command frames (classic: 4 joints per frame; FD: all joints in one frame) and one feedback
/// frame per joint (a two-axis module sends two); an elastic joint sends on classic CAN an 8-byte
/// motor-feedback frame besides, on CAN FD one 16-byte frame instead of its 8-byte one;
/// worst-case bit stuffing (Davis et al. 2007; ISO 11898-1:2015), at the given bus load. The
/// budget depends on the joint counts only.
#[derive(Debug, clap::Args)]
pub struct BusBudgetArgs {
    /// Number of modules on the bus (1 to 32).
    #[arg(long)]
    pub modules: usize,
    /// Total number of joints of those modules (1 to 32; each module has 0 to 4 joints, and a
    /// J-joint module occupies J bus addresses); default: one joint per module.
    #[arg(long)]
    pub joints: Option<usize>,
    /// How many of those joints are elastic (0 to the joint count): each also sends its motor side
    /// (motor position and velocity, link-referred) every cycle — on classic CAN as a second
    /// 8-byte frame, on CAN FD (--fd-data-bitrate) in one 16-byte frame instead of the 8-byte
    /// feedback frame.
    #[arg(long, value_name = "COUNT", default_value_t = 0)]
    pub elastic_joints: usize,
    /// Nominal (arbitration) bit rate, bit/s.
    #[arg(long, default_value_t = 1_000_000)]
    pub bitrate: u32,
    /// CAN FD data-phase bit rate, bit/s; omit for classic CAN.
    #[arg(long)]
    pub fd_data_bitrate: Option<u32>,
    /// Largest bus load the cyclic traffic may use, in (0, 1]; the rest is left for heartbeats,
    /// emergencies and record transfers.
    #[arg(long, default_value_t = 0.75)]
    pub load: f64,
    /// Print a single JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &BusBudgetArgs) -> CmdResult {
    let (bus, b) = budget(args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&to_json(args, &b))?);
    } else {
        println!("{}", headline(args, bus, &b));
        println!("  frames per cycle  {}", b.frames_per_cycle);
        println!(
            "  bits per cycle    {} (worst-case stuffing; {} at the data rate)",
            b.bits_per_cycle, b.data_phase_bits
        );
        println!("  bus time          {:.1} µs", b.bus_time_us);
        println!("  cycle             {:.1} µs", b.cycle_us);
        println!("  max rate          {:.1} Hz", b.max_rate_hz);
    }
    Ok(ExitCode::SUCCESS)
}

/// The bus and the budget `args` ask for; `Err` names the argument that is out of range.
fn budget(args: &BusBudgetArgs) -> Result<(Bus, CycleBudget), String> {
    let bus = match args.fd_data_bitrate {
        None => Bus::Classic { bitrate: args.bitrate },
        Some(data) => Bus::Fd { nominal: args.bitrate, data },
    };
    let joints = args.joints.unwrap_or(args.modules);
    if args.modules == 0 || args.modules > MAX_NODES {
        return Err(format!("{} modules: the bus addresses 1 to {MAX_NODES} modules", args.modules));
    }
    if joints > MAX_UNITS * args.modules || joints.max(args.modules) > MAX_NODES {
        return Err(format!(
            "{joints} joints on {} modules: at most {MAX_UNITS} joints per module and {MAX_NODES} bus addresses (a J-joint module takes J)",
            args.modules
        ));
    }
    if args.elastic_joints > joints {
        return Err(format!(
            "--elastic-joints {}: more elastic joints than the {joints} joints on the bus",
            args.elastic_joints
        ));
    }
    let b = elastic_cycle_budget(joints, args.elastic_joints, bus, args.load).map_err(|e| e.to_string())?;
    Ok((bus, b))
}

/// The first line of the text output: what was counted.
fn headline(args: &BusBudgetArgs, bus: Bus, b: &CycleBudget) -> String {
    let kind = match bus {
        Bus::Classic { bitrate } => format!("classic CAN {} kbit/s", bitrate / 1000),
        Bus::Fd { nominal, data } => format!("CAN FD {}/{} kbit/s", nominal / 1000, data / 1000),
    };
    let elastic = match (b.elastic_joints, bus) {
        (0, _) => String::new(),
        (e, Bus::Classic { .. }) => format!(", {e} elastic: + one 8-byte motor-feedback frame each"),
        (e, Bus::Fd { .. }) => format!(", {e} elastic: one 16-byte frame each instead, motor side included"),
    };
    format!(
        "{} joints of {} modules on {kind}, load ≤ {:.0} % (one 8-byte feedback frame per joint{elastic})",
        b.joints,
        args.modules,
        args.load * 100.0
    )
}

fn to_json(args: &BusBudgetArgs, b: &CycleBudget) -> serde_json::Value {
    serde_json::json!({
        "modules": args.modules,
        "joints": b.joints,
        "elastic_joints": b.elastic_joints,
        "frames_per_cycle": b.frames_per_cycle,
        "bits_per_cycle": b.bits_per_cycle,
        "cycle_us": round3(b.cycle_us),
        "max_rate_hz": round3(b.max_rate_hz),
        "bus": if args.fd_data_bitrate.is_some() { "can-fd" } else { "classic" },
        "bitrate": args.bitrate,
        "fd_data_bitrate": args.fd_data_bitrate,
        "load": args.load,
        "data_phase_bits": b.data_phase_bits,
        "bus_time_us": round3(b.bus_time_us),
    })
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(modules: usize, fd: Option<u32>, load: f64) -> BusBudgetArgs {
        BusBudgetArgs {
            modules,
            joints: None,
            elastic_joints: 0,
            bitrate: 1_000_000,
            fd_data_bitrate: fd,
            load,
            json: true,
        }
    }

    #[test]
    fn json_has_the_documented_keys_and_meets_the_issue_goals() {
        let a = args(6, None, 0.75);
        let b = elastic_cycle_budget(6, 0, Bus::Classic { bitrate: 1_000_000 }, 0.75).unwrap();
        let v = to_json(&a, &b);
        for k in ["modules", "joints", "frames_per_cycle", "bits_per_cycle", "cycle_us", "max_rate_hz"] {
            assert!(v.get(k).is_some(), "{k}");
        }
        assert_eq!((v["modules"].as_u64(), v["joints"].as_u64()), (Some(6), Some(6)));
        assert!(v["max_rate_hz"].as_f64().unwrap() >= 650.0);
        let fd = elastic_cycle_budget(6, 0, Bus::Fd { nominal: 1_000_000, data: 5_000_000 }, 0.75).unwrap();
        assert!(to_json(&args(6, Some(5_000_000), 0.75), &fd)["max_rate_hz"].as_f64().unwrap() >= 1500.0);
    }

    #[test]
    fn bad_arguments_are_errors() {
        assert!(run(&args(0, None, 0.75)).is_err());
        assert!(run(&args(MAX_NODES + 1, None, 0.75)).is_err());
        assert!(run(&args(6, None, 0.0)).is_err());
        assert!(run(&args(6, None, 1.5)).is_err());
        assert!(run(&args(6, Some(0), 0.75)).is_err());
        assert!(run(&BusBudgetArgs { bitrate: 0, ..args(6, None, 0.75) }).is_err());
        assert!(
            run(&BusBudgetArgs { joints: Some(9), ..args(2, None, 0.75) }).is_err(),
            "more than 4 joints per module"
        );
        assert!(run(&BusBudgetArgs { joints: Some(33), ..args(20, None, 0.75) }).is_err());
        assert!(run(&BusBudgetArgs { joints: Some(0), ..args(2, None, 0.75) }).is_err());
    }

    #[test]
    fn elastic_joints_add_their_motor_frames_and_may_not_outnumber_the_joints() {
        let classic = Bus::Classic { bitrate: 1_000_000 };
        // tum2r: two elastic joints on two modules.
        let a = BusBudgetArgs { joints: Some(2), elastic_joints: 2, ..args(2, None, 0.75) };
        assert!(run(&a).is_ok());
        let b = elastic_cycle_budget(2, 2, classic, 0.75).unwrap();
        let v = to_json(&a, &b);
        assert_eq!(v["elastic_joints"], 2);
        assert_eq!(v["frames_per_cycle"], 1 + 1 + 2 + 2);
        let rigid = elastic_cycle_budget(2, 0, classic, 0.75).unwrap();
        assert!(v["max_rate_hz"].as_f64().unwrap() < rigid.max_rate_hz);
        let e = run(&BusBudgetArgs { elastic_joints: 3, ..a }).unwrap_err().to_string();
        assert!(e.contains("--elastic-joints 3") && e.contains("2 joints"), "{e}");
        // The default joint count (one per module) bounds it too.
        assert!(run(&BusBudgetArgs { elastic_joints: 7, ..args(6, None, 0.75) }).is_err());
        assert!(run(&BusBudgetArgs { elastic_joints: 6, ..args(6, Some(5_000_000), 0.75) }).is_ok());
    }

    #[test]
    fn on_can_fd_seven_elastic_joints_send_one_16_byte_frame_each_and_fit_1_khz() {
        // mixed7: 8 modules, 7 joints, all elastic, 1 / 5 Mbit/s, 75 % load.
        let fd = BusBudgetArgs { joints: Some(7), elastic_joints: 7, ..args(8, Some(5_000_000), 0.75) };
        let (bus, b) = budget(&fd).unwrap();
        assert_eq!(b.frames_per_cycle, 1 + 1 + 7, "one frame per joint, elastic or not");
        assert!(b.max_rate_hz >= 1000.0, "{}", b.max_rate_hz);
        let rigid = budget(&BusBudgetArgs { elastic_joints: 0, ..fd }).unwrap().1;
        assert!(b.max_rate_hz < rigid.max_rate_hz, "{} vs rigid {}", b.max_rate_hz, rigid.max_rate_hz);
        assert!(headline(&fd, bus, &b).contains("7 elastic: one 16-byte frame each"), "{}", headline(&fd, bus, &b));
        // Classic CAN keeps the two 8-byte frames: 1 + 2 + 14 frames, far below 1 kHz.
        let classic = BusBudgetArgs { fd_data_bitrate: None, ..fd };
        let (bus, c) = budget(&classic).unwrap();
        assert_eq!(c.frames_per_cycle, 1 + 2 + 7 + 7);
        assert!(c.max_rate_hz < 500.0, "{}", c.max_rate_hz);
        assert!(headline(&classic, bus, &c).contains("+ one 8-byte motor-feedback frame each"));
    }

    #[test]
    fn budget_counts_per_joint_not_per_module() {
        // lwa4p: three two-axis modules = six joints = six feedback frames.
        let three = BusBudgetArgs { joints: Some(6), ..args(3, None, 0.75) };
        let b = elastic_cycle_budget(6, 0, Bus::Classic { bitrate: 1_000_000 }, 0.75).unwrap();
        let v = to_json(&three, &b);
        assert_eq!((v["modules"].as_u64(), v["joints"].as_u64()), (Some(3), Some(6)));
        assert_eq!(v["frames_per_cycle"], 1 + 2 + 6);
        assert!(run(&three).is_ok());
    }
}

//! The transport scene closed loop without wires: paper B's controller at 20 ms on the
//! [`TransportWorld`] stepped at 1 ms, as the emulators would step it. Fast (simulated time),
//! so it pins the scene's physics (spring sign, reach of the path, 73 Hz chain) independently
//! of the sockets; `bridge/tests/scenario_transport.rs` runs the same scene over the wires.

use controllers::transport::{TransportController, TransportInput, TransportParams};
use drivers::sawyer::JointTarget;
use hil_tests::plug::{GripPhase, TransportWorld, TransportWorldConfig};

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn the_transport_controller_follows_the_guiding_hand_offline() {
    let mut cfg = TransportWorldConfig::default();
    if let Ok(v) = std::env::var("SEED") {
        cfg.seed = v.parse().unwrap();
    }
    let mut world = TransportWorld::new(cfg);
    let params = TransportParams::experiment1();
    let mut ctl = TransportController::new(params);
    let mut target = JointTarget::Velocity([0.0; 7]);
    // The run biases the sensor before the hand grips: the tool load's weight reads zero.
    let bias = world.reading();
    let mut max_dev = 0.0f64;
    let limits = controllers::model::sawyer::limits();
    let mut margin = f64::INFINITY;
    for _ in 0..(128.0 / 0.02) as usize {
        for _ in 0..20 {
            world.step(0.001, &target);
        }
        let s = world.sawyer();
        for j in 0..7 {
            margin = margin
                .min(s.q()[j] - limits.q_min[j])
                .min(limits.q_max[j] - s.q()[j]);
        }
        if std::env::var("V").is_ok() && (s.time() * 50.0).round() as u64 % 100 == 0 {
            println!(
                "t {:.0} q {:.0?}",
                s.time(),
                s.q().map(f64::to_degrees).as_slice()
            );
        }
        let w = world.reading() - bias;
        let out = ctl.step(&TransportInput {
            dt: 0.02,
            q: *s.q(),
            dq: *s.dq(),
            wrench: [w[0], w[1], w[2], w[3], w[4], w[5]],
            wrench_seq: None,
        });
        let d = out.diagnostics;
        max_dev = max_dev
            .max(wrap(d.rpy[0] - params.roll.reference).abs())
            .max(wrap(d.rpy[1] - params.pitch.reference).abs());
        if std::env::var("V").is_ok()
            && (wrap(d.rpy[0] - params.roll.reference)
                .abs()
                .max(wrap(d.rpy[1] - params.pitch.reference).abs()))
            .to_degrees()
                > 1.0
        {
            println!(
                "dev t {:.2} rpy {:.3?} a1 {:?} phi1 {:.4?} ranks {:?} l1 {:.3?}",
                world.sawyer().time(),
                d.rpy.map(f64::to_degrees),
                d.active1,
                d.phi1,
                d.level_rank,
                d.level_ddq[0]
            );
        }
        let v = out.dq_command;
        target = JointTarget::Velocity([v[0], v[1], v[2], v[3], v[4], v[5], v[6]]);
    }
    let GripPhase::LetGo(let_go) = world.phase() else {
        panic!("the hand should have let go: {:?}", world.phase());
    };
    let tr = world.trace();
    let held: Vec<_> = tr.iter().filter(|s| s.holding).collect();
    let tool_path: f64 = held.windows(2).map(|p| dist(&p[1].grip, &p[0].grip)).sum();
    let hand_path: f64 = held.windows(2).map(|p| dist(&p[1].hand, &p[0].hand)).sum();
    let worst = held
        .iter()
        .map(|s| dist(&s.grip, &s.hand))
        .fold(0.0, f64::max);
    let last = held.last().unwrap();
    // After letting go, the tool comes to rest: displacement over the last 3 s.
    let after: Vec<_> = tr.iter().filter(|s| s.time > let_go + 1.0).collect();
    let drift = dist(&after.first().unwrap().grip, &after.last().unwrap().grip);
    println!(
        "max roll/pitch deviation {:.3}°, tool path {tool_path:.2} m (hand {hand_path:.2} m), worst offset {worst:.3} m, final offset {:.3} m, drift after let-go {drift:.4} m",
        max_dev.to_degrees(),
        dist(&last.grip, &last.hand)
    );
    println!("closest approach to a joint limit {margin:.3} rad");
    // The bridge's supervisor stops 0.05 rad before a limit.
    assert!(
        margin > 0.1,
        "the path drives a joint to {margin} rad of its limit"
    );
    // The 1° band plus the one-side SMC's boundary layer (paper B: "maximum deviation about
    // 0.2°"; docs/experiments.md explains why that is read as beyond the band).
    assert!(
        max_dev.to_degrees() < 1.2,
        "roll/pitch left the 1° band by more than 0.2°"
    );
    assert!(
        dist(&last.grip, &last.hand) < 0.02,
        "the tool did not follow"
    );
    assert!(worst < 0.05, "the tool lagged {worst} m behind the hand");
    assert!(tool_path > 0.9 * hand_path && tool_path < 1.5 * hand_path);
    assert!(drift < 0.005, "the tool still moves after the hand let go");
}

#[test]
fn start_configurations_sit_inside_the_allowed_region_away_from_the_limits() {
    let p1 = TransportParams::experiment1();
    let w1 = TransportWorldConfig::for_controller(&p1).unwrap();
    // Experiment 1: paper B's q0 is already inside (roll 179.9°, pitch −0.02°): barely moved.
    let q0 = controllers::model::Joints::from(p1.q0);
    assert!((w1.sawyer.q0 - q0).amax() < 0.01, "{:?}", w1.sawyer.q0);
    let p2 = TransportParams::experiment2();
    let w2 = TransportWorldConfig::for_controller(&p2).unwrap();
    let pose = controllers::model::sawyer::tool_kinematics(&w2.sawyer.q0, &w2.hand_to_sensor).0;
    let rpy = controllers::model::rpy_from_rotation(pose.rotation.to_rotation_matrix().matrix());
    assert!((wrap(rpy.x - p2.roll.reference)).abs() < 1e-6);
    assert!(rpy.y.abs() < 1e-6 && rpy.z.abs() < 1e-6, "{rpy:?}");
    let l = controllers::model::sawyer::limits();
    for j in 0..7 {
        let m = (w2.sawyer.q0[j] - l.q_min[j]).min(l.q_max[j] - w2.sawyer.q0[j]);
        assert!(m > 0.5, "joint {j} starts {m} rad from its limit");
    }
    println!(
        "experiment 2 start (deg): {:.1?}",
        w2.sawyer.q0.map(f64::to_degrees).as_slice()
    );
}

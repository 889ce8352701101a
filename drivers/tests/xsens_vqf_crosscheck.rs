//! Our Awinda orientation path against the VQF authors' reference implementation: PyPI
//! `vqf` 2.1.2 (class `VQF`, the C++ full VQF that `vqf-rs` 0.3 ports), installed by
//! `scripts/peers/vqf/setup.sh` into `<repo>/.venv-vqf` (or `HRC_VQF_PYTHON`).
//!
//! Input: 40 s of emulated MTw snapshots at 100 Hz (hand motion after 5 s of rest, a magnetic
//! disturbance from 20 s to 26 s, gyro bias and noise), turned into gyro/acc/mag by the
//! Awinda pipeline. The same samples go through our `OrientationTracker` (9D with the
//! magnetometer, 6D without) and through the reference `VQF` with the same parameters.
//! Without the venv the test fails with the reason, unless `HRC_SKIP_INTEROP=1`, in which
//! case it prints `skipped: ...`.

#[path = "common/rerun.rs"]
mod rerun;

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use drivers::xsens::awinda::{ImuSample, SampleKind};
use drivers::xsens::driver::MtwData;
use drivers::xsens::motion::{HandMotion, MagneticDisturbance};
use drivers::xsens::orientation::{AwindaPipeline, OrientationConfig, OrientationTracker};
use drivers::xsens::quat::{self, Quat};
use drivers::xsens::station_emulator::{MtwSensorModel, MtwSimulator};

const RATE: u16 = 100;
const SECONDS: usize = 40;
/// Largest angle (degrees) allowed between our quaternion and the reference's. vqf-rs is a
/// line-by-line port of the same C++ in the same precision (f64), fed identical inputs, so
/// the two agree up to float rounding (libm sin/cos/exp/atan2 and operation order): the
/// measured maximum is 1.3e-14° (bias estimates bit-identical). A porting error or a
/// parameter mismatch is far larger (tau_acc 3.3 s instead of 3 s: 0.066°); 1e-6° separates them.
const MAX_ANGLE_DEG: f64 = 1e-6;

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The reference peer's python, or why it is not usable.
fn vqf_python() -> Result<PathBuf, String> {
    let py = std::env::var_os("HRC_VQF_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv-vqf/bin/python"));
    if !py.exists() {
        return Err(format!(
            "VQF reference venv missing ({}); run `bash scripts/peers/vqf/setup.sh`",
            py.display()
        ));
    }
    Ok(py)
}

/// The live IMU samples the Awinda pipeline reconstructs from emulated snapshots, with the
/// pipeline's own (9D) estimates.
fn emulated_samples() -> (Vec<ImuSample>, Vec<Quat>) {
    let source = MagneticDisturbance {
        inner: HandMotion::default(),
        during: (20.0, 26.0),
        field: [0.25, -0.1, 0.3],
    };
    let mut mtw = MtwSimulator::new(
        0x00B4_1000,
        MtwSensorModel::default(),
        Box::new(source),
        1,
        7,
    );
    let mut pipeline = AwindaPipeline::new(RATE, OrientationConfig::default());
    let (mut samples, mut estimates) = (Vec::new(), Vec::new());
    for k in 0..=SECONDS * usize::from(RATE) {
        let d = MtwData {
            t_ns: k as u64 * 10_000_000,
            bus_id: 1,
            snapshot: mtw.next_snapshot(RATE),
            retransmitted: false,
            rssi: None,
        };
        let (est, imu) = pipeline.push_snapshot(&d);
        samples.extend(imu);
        estimates.extend(est.iter().map(|e| e.quaternion));
    }
    (samples, estimates)
}

/// One line of the reference's output.
#[derive(Debug)]
struct Reference {
    q6: Quat,
    q9: Quat,
    bias: [f64; 3],
    rest: bool,
    mag_dist: bool,
}

fn run_reference(
    py: &PathBuf,
    ts: f64,
    cfg: &OrientationConfig,
    s: &[ImuSample],
) -> Vec<Reference> {
    let mut input = format!("{ts} {} {}\n", cfg.tau_acc, cfg.tau_mag);
    for x in s {
        let (g, a) = (x.angular_rate, x.specific_force);
        input += &format!("{} {} {} {} {} {}", g[0], g[1], g[2], a[0], a[1], a[2]);
        if let Some(m) = x.magnetic_field {
            input += &format!(" {} {} {}", m[0], m[1], m[2]);
        }
        input.push('\n');
    }
    let path = std::env::temp_dir().join(format!("vqf-crosscheck-{}.txt", std::process::id()));
    std::fs::File::create(&path)
        .and_then(|mut f| f.write_all(input.as_bytes()))
        .expect("write the input file");
    let out = Command::new(py)
        .arg(repo_root().join("scripts/peers/vqf/vqf_reference.py"))
        .stdin(std::fs::File::open(&path).expect("input file"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .expect("the reference runs");
    let _ = std::fs::remove_file(&path);
    assert!(
        out.status.success(),
        "vqf_reference.py failed: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("number"))
                .collect();
            assert_eq!(v.len(), 13, "reference line {l:?}");
            Reference {
                q6: [v[0], v[1], v[2], v[3]],
                q9: [v[4], v[5], v[6], v[7]],
                bias: [v[8], v[9], v[10]],
                rest: v[11] != 0.0,
                mag_dist: v[12] != 0.0,
            }
        })
        .collect()
}

/// Rotation angle (degrees) between two unit quaternions, q and −q being the same rotation.
fn angle_deg(a: Quat, b: Quat) -> f64 {
    let d = quat::mul(quat::conj(a), b);
    let v = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    (2.0 * v.atan2(d[0].abs())).to_degrees()
}

#[test]
fn orientation_matches_the_reference_vqf() {
    let py = match vqf_python() {
        Ok(p) => p,
        Err(why) => {
            if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
                rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
                return;
            }
            panic!("{why}; set HRC_SKIP_INTEROP=1 to skip the interop tests explicitly");
        }
    };
    let cfg = OrientationConfig::default();
    let ts = 1.0 / f64::from(RATE);
    let (samples, pipeline_q9) = emulated_samples();
    assert_eq!(samples.len(), SECONDS * usize::from(RATE));
    assert_eq!(pipeline_q9.len(), samples.len());
    // No loss: every interval is one frame, so update_gyr_with_ts(dt) is updateGyr(gyrTs).
    assert!(
        samples
            .iter()
            .all(|s| s.kind == SampleKind::Live && s.dt == ts)
    );
    let with_mag = samples
        .iter()
        .filter(|s| s.magnetic_field.is_some())
        .count();
    assert_eq!(
        with_mag,
        samples.len(),
        "every emulated snapshot marks mag as new"
    );

    let reference = run_reference(&py, ts, &cfg, &samples);
    assert_eq!(reference.len(), samples.len());

    // Our 6D path: the same tracker without the magnetometer.
    let mut tracker6 = OrientationTracker::new(
        RATE,
        OrientationConfig {
            use_magnetometer: false,
            ..cfg
        },
    );
    // The filter state the tracker does not expose, from vqf-rs built the same way.
    let mut state = vqf_rs::VQF::new(
        ts,
        None,
        None,
        Some(vqf_rs::Params {
            tau_acc: cfg.tau_acc,
            tau_mag: cfg.tau_mag,
            ..Default::default()
        }),
    );
    let (mut max9, mut max6, mut max_bias) = (0.0f64, 0.0f64, 0.0f64);
    let (mut rest_seen, mut dist_seen) = (0, 0);
    for (k, (s, r)) in samples.iter().zip(&reference).enumerate() {
        max9 = max9.max(angle_deg(pipeline_q9[k], r.q9));
        let q6 = tracker6.update(s).expect("live sample").quaternion;
        max6 = max6.max(angle_deg(q6, r.q6));
        state.update_gyr_with_ts(s.angular_rate, s.dt);
        state.update_acc(s.specific_force);
        if let Some(m) = s.magnetic_field {
            state.update_mag(m);
        }
        let (bias, _) = state.bias_estimate();
        for (a, b) in bias.iter().zip(r.bias) {
            max_bias = max_bias.max((a - b).abs());
        }
        assert_eq!(
            state.rest_detected(),
            r.rest,
            "rest detection at sample {k}"
        );
        assert_eq!(
            state.mag_dist_detected(),
            r.mag_dist,
            "mag disturbance at {k}"
        );
        rest_seen += usize::from(r.rest);
        dist_seen += usize::from(r.mag_dist);
    }
    println!(
        "vqf-rs (our OrientationTracker) vs PyPI vqf 2.1.2 VQF over {} samples: max angle 9D \
         {max9:.3e} deg, 6D {max6:.3e} deg; max bias difference {max_bias:.3e} rad/s; rest \
         detected in {rest_seen}, magnetic disturbance in {dist_seen} samples (both agree)",
        samples.len()
    );
    // The sequence exercised rest bias estimation and magnetic disturbance rejection.
    assert!(rest_seen > 100, "rest phase detected: {rest_seen}");
    assert!(dist_seen > 100, "disturbance detected: {dist_seen}");
    assert!(max9 <= MAX_ANGLE_DEG, "9D differs by {max9} deg");
    assert!(max6 <= MAX_ANGLE_DEG, "6D differs by {max6} deg");
    assert!(
        max_bias <= 1e-9,
        "bias estimates differ by {max_bias} rad/s"
    );
}

//! `bridge model panda|sawyer --q q1,...,q7 [--no-hand] [--deg] [--json]`: evaluate the robot
//! models at one configuration (poses, Jacobians, and for the Panda M(q) and g(q)).

use std::fmt::Write as _;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use controllers::model::panda::{Frame, Panda};
use controllers::model::{Jacobian, Joints, sawyer};
use serde_json::{Value, json};

/// Which robot model to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Robot {
    /// Franka Emika Panda (flange and TCP frames, M(q), g(q)).
    Panda,
    /// Rethink Sawyer (`right_hand` frame).
    Sawyer,
}

/// Arguments of `bridge model`.
#[derive(Debug, Clone, Args)]
pub struct ModelArgs {
    /// The robot.
    #[arg(value_enum)]
    pub robot: Robot,
    /// Seven joint angles, comma-separated (rad, or degrees with --deg).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_joints)]
    pub q: Joints,
    /// Panda only: M and g for the arm alone, without the Franka Hand's mass.
    #[arg(long)]
    pub no_hand: bool,
    /// The angles in --q are degrees.
    #[arg(long)]
    pub deg: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Parse "q1,...,q7" into joint values; exactly seven finite numbers.
pub fn parse_joints(s: &str) -> Result<Joints, String> {
    let mut q = Joints::zeros();
    let mut n = 0;
    for part in s.split(',') {
        let part = part.trim();
        if n >= 7 {
            return Err(format!("expected 7 joint values, got more in {s:?}"));
        }
        let v: f64 = part
            .parse()
            .map_err(|e| format!("joint {}: {part:?}: {e}", n + 1))?;
        if !v.is_finite() {
            return Err(format!("joint {}: {part:?} is not finite", n + 1));
        }
        q[n] = v;
        n += 1;
    }
    if n != 7 {
        return Err(format!("expected 7 joint values, got {n}"));
    }
    Ok(q)
}

/// A column-major `r`×`c` matrix (nalgebra's storage order) as nested row arrays.
fn rows_of(col_major: &[f64], r: usize, c: usize) -> Value {
    Value::Array(
        (0..r)
            .map(|i| Value::Array((0..c).map(|j| json!(col_major[j * r + i])).collect()))
            .collect(),
    )
}

fn vec7(v: &Joints) -> Value {
    Value::Array(v.iter().map(|x| json!(x)).collect())
}

fn to_rad(args: &ModelArgs) -> Joints {
    if args.deg {
        args.q.map(f64::to_radians)
    } else {
        args.q
    }
}

/// The model evaluated at `args.q`, as the JSON document `bridge model --json` prints.
///
/// Panda: `{"robot","q","with_hand","within_limits","frames":{"flange":{"T","J"},
/// "tcp":{"T","J"}},"M","g"}`; Sawyer: `{"robot","q","within_limits","frames":{"right_hand":
/// {"T","J_base","J_tool"}}}`. T is row-major 4×4, J 6×7 with rows vx vy vz wx wy wz (base axes
/// unless `J_tool`), q in rad.
pub fn report(args: &ModelArgs) -> Result<Value> {
    let q = to_rad(args);
    match args.robot {
        Robot::Panda => {
            let p = Panda::new(!args.no_hand);
            let frame = |f: Frame| {
                json!({
                    "T": rows_of(p.pose_matrix(&q, f).as_slice(), 4, 4),
                    "J": rows_of(p.jacobian(&q, f).as_slice(), 6, 7),
                })
            };
            Ok(json!({
                "robot": "panda",
                "q": vec7(&q),
                "with_hand": !args.no_hand,
                "within_limits": Panda::limits().position_ok(&q),
                "frames": {
                    "flange": frame(Frame::Flange),
                    "tcp": frame(Frame::Tcp),
                },
                "M": rows_of(p.mass_matrix(&q).as_slice(), 7, 7),
                "g": vec7(&p.gravity(&q)),
            }))
        }
        Robot::Sawyer => {
            if args.no_hand {
                bail!("--no-hand applies to the Panda only");
            }
            let (_, jb, jt) = sawyer::kinematics(&q);
            Ok(json!({
                "robot": "sawyer",
                "q": vec7(&q),
                "within_limits": sawyer::limits().position_ok(&q),
                "frames": {
                    "right_hand": {
                        "T": rows_of(sawyer::forward_kinematics_matrix(&q).as_slice(), 4, 4),
                        "J_base": rows_of(jb.as_slice(), 6, 7),
                        "J_tool": rows_of(jt.as_slice(), 6, 7),
                    }
                },
            }))
        }
    }
}

/// A column-major `r`×`c` matrix as a titled text table.
fn table(out: &mut String, title: &str, col_major: &[f64], r: usize, c: usize) {
    let _ = writeln!(out, "{title}");
    for i in 0..r {
        for j in 0..c {
            let _ = write!(out, " {:>10.6}", col_major[j * r + i]);
        }
        out.push('\n');
    }
}

fn joint_line(out: &mut String, title: &str, v: &Joints) {
    let _ = write!(out, "{title:<8}");
    for x in v.iter() {
        let _ = write!(out, " {x:>10.6}");
    }
    out.push('\n');
}

fn frame_tables(out: &mut String, name: &str, t: &[f64], j: &[(&str, Jacobian)]) {
    table(out, &format!("T_base_{name} (4x4)"), t, 4, 4);
    for (what, jac) in j {
        table(
            out,
            &format!("{what} of {name} (rows vx vy vz wx wy wz)"),
            jac.as_slice(),
            6,
            7,
        );
    }
}

/// The model evaluated at `args.q` as readable text.
pub fn render_text(args: &ModelArgs) -> Result<String> {
    let q = to_rad(args);
    let mut out = String::new();
    match args.robot {
        Robot::Panda => {
            let p = Panda::new(!args.no_hand);
            let _ = writeln!(
                out,
                "Panda ({})",
                if args.no_hand {
                    "arm only"
                } else {
                    "arm + Franka Hand"
                }
            );
            joint_line(&mut out, "q [rad]", &q);
            if !Panda::limits().position_ok(&q) {
                out.push_str("note: q is outside the Panda's joint limits\n");
            }
            for (f, name) in [(Frame::Flange, "flange"), (Frame::Tcp, "tcp")] {
                frame_tables(
                    &mut out,
                    name,
                    p.pose_matrix(&q, f).as_slice(),
                    &[("J (base axes)", p.jacobian(&q, f))],
                );
            }
            table(&mut out, "M(q)", p.mass_matrix(&q).as_slice(), 7, 7);
            joint_line(&mut out, "g(q)", &p.gravity(&q));
        }
        Robot::Sawyer => {
            if args.no_hand {
                bail!("--no-hand applies to the Panda only");
            }
            out.push_str("Sawyer\n");
            joint_line(&mut out, "q [rad]", &q);
            if !sawyer::limits().position_ok(&q) {
                out.push_str("note: q is outside the Sawyer's joint limits\n");
            }
            let (_, jb, jt) = sawyer::kinematics(&q);
            frame_tables(
                &mut out,
                "right_hand",
                sawyer::forward_kinematics_matrix(&q).as_slice(),
                &[("J_base (base axes)", jb), ("J_tool (right_hand axes)", jt)],
            );
        }
    }
    Ok(out)
}

/// Run `bridge model`: the text to print on standard output.
pub fn run(args: &ModelArgs) -> Result<String> {
    if args.json {
        Ok(serde_json::to_string_pretty(&report(args)?)?)
    } else {
        render_text(args)
    }
}

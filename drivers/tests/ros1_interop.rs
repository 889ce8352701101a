//! The Sawyer's ROS 1 wire against real ROS 1: Debian's `rosmaster`, `rospy`, `rostopic` and
//! `genpy` (installed by `scripts/peers/ros1/setup.sh`), each test in a private network
//! namespace of its own (`unshare(CLONE_NEWNET)` on a thread, loopback up), with its own master
//! on 127.0.0.1, stopped after.
//!
//! - our driver against a rospy Intera stand-in (`scripts/peers/ros1/intera_standin.py`):
//!   commands received with exact values, joint states consumed, enable / stop / reset
//!   confirmed, the timeout hold observed, the e-stop reported;
//! - rospy and rostopic read our emulator and command it;
//! - misbehaving peers (wrong md5sum, garbage, a peer hanging mid-message, a master restart);
//! - genpy regenerates the golden bytes of `protocol/tests/data/ros1_golden.txt`.
//!
//! Without ROS the tests FAIL with the reason, unless `HRC_SKIP_INTEROP=1` (then they print
//! `skipped: ...`).

#[path = "common/rerun.rs"]
mod rerun;

use std::io::Read as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use drivers::sawyer::ros1_node::{self, NodeConfig, NodeEvent, Ros1Node};
use drivers::sawyer::{
    Button, SawyerEvent, SawyerRos1Client, SawyerRos1Config, SawyerRos1Emulator,
    SawyerRos1EmulatorConfig, SawyerRos1Error, Source,
};
use protocol::ros1::msg::{JointState, RosMessage, UInt16};
use protocol::ros1::tcpros::{ConnectionHeader, FrameDecoder};
use protocol::ros1::xmlrpc::Value;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

const PY: &str = "/usr/bin/python3";
const WAIT: Duration = Duration::from_secs(5);

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Why ROS 1 cannot be used here, if it cannot.
fn ros_missing() -> Option<String> {
    if !std::path::Path::new("/usr/bin/rosmaster").exists() {
        return Some(
            "Debian's rosmaster is not installed (run `bash scripts/peers/ros1/setup.sh`)".into(),
        );
    }
    let ok = Command::new(PY)
        .args(["-c", "import rospy, genpy, rostopic, sensor_msgs.msg"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    (!ok).then(|| "rospy/genpy/rostopic do not import in /usr/bin/python3 (run `bash scripts/peers/ros1/setup.sh`)".into())
}

/// Fails with `why`, or prints `skipped: why` when HRC_SKIP_INTEROP=1.
fn unavailable(why: &str) {
    if std::env::var("HRC_SKIP_INTEROP").as_deref() == Ok("1") {
        rerun::skipped(&format!("{why} (HRC_SKIP_INTEROP=1)"));
    } else {
        panic!("{why}; set HRC_SKIP_INTEROP=1 to skip the interop tests explicitly");
    }
}

/// The generated rospy classes of intera_core_msgs (once per process).
fn python_path() -> PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("hrc-ros1py-{}", std::process::id()));
        let st = Command::new("bash")
            .arg(repo_root().join("scripts/peers/ros1/genmsgs.sh"))
            .arg(&dir)
            .status()
            .expect("run genmsgs.sh");
        assert!(st.success(), "genmsgs.sh failed");
        dir
    })
    .clone()
}

/// A child process killed (by its own pid) when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// SIGINT (rospy's clean shutdown), then its stdout, within 10 s.
    fn interrupt_and_output(mut self) -> String {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.0.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut out = String::new();
        if let Some(mut o) = self.0.stdout.take() {
            let _ = o.read_to_string(&mut out);
        }
        out
    }
}

fn ros_env(cmd: &mut Command, master: &str, home: &std::path::Path) {
    cmd.env("ROS_IP", "127.0.0.1")
        .env("ROS_MASTER_URI", master)
        .env("ROS_HOME", home)
        .env("ROS_LOG_DIR", home.join("log"))
        .env("PYTHONPATH", python_path());
}

/// Starts Debian's rosmaster on 127.0.0.1:`port` and waits until it answers.
async fn start_master(port: u16, home: &std::path::Path) -> Proc {
    let master = format!("http://127.0.0.1:{port}/");
    let mut c = Command::new("/usr/bin/rosmaster");
    c.args(["--core", "-p", &port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    ros_env(&mut c, &master, home);
    let p = Proc(c.spawn().expect("spawn rosmaster"));
    let t0 = Instant::now();
    loop {
        if ros1_node::ros_call(&master, "getPid", &["/probe".into()], None)
            .await
            .is_ok()
        {
            return p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "rosmaster did not come up"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn python(script: &str, args: &[&str], master: &str, home: &std::path::Path) -> Proc {
    let mut c = Command::new(PY);
    c.arg(repo_root().join("scripts/peers/ros1").join(script))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    ros_env(&mut c, master, home);
    Proc(c.spawn().expect("spawn python"))
}

/// Runs `body(master_uri, ros_home)` in a fresh network namespace with a rosmaster.
fn with_ros<F, Fut>(body: F)
where
    F: FnOnce(String, PathBuf) -> Fut + Send + 'static,
    Fut: std::future::Future<Output = ()>,
{
    if let Some(why) = ros_missing() {
        unavailable(&why);
        return;
    }
    let _ = python_path();
    let (tx, rx) = std::sync::mpsc::channel::<Result<(), String>>();
    let h = std::thread::spawn(move || {
        // SAFETY: unshare only changes this thread's network namespace.
        if unsafe { libc::unshare(libc::CLONE_NEWNET) } != 0 {
            let _ = tx.send(Err(format!(
                "unshare(CLONE_NEWNET) failed: {} (needs root)",
                std::io::Error::last_os_error()
            )));
            return;
        }
        let up = Command::new("ip")
            .args(["link", "set", "lo", "up"])
            .status();
        if !matches!(up, Ok(s) if s.success()) {
            let _ = tx.send(Err(format!("`ip link set lo up` failed: {up:?}")));
            return;
        }
        let _ = tx.send(Ok(()));
        // Worker threads are created from this thread and so share its namespace; the tests
        // block on rostopic/rospy children, so the node's tasks need a worker of their own.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("runtime");
        let home = std::env::temp_dir().join(format!(
            "hrc-ros1-home-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        std::fs::create_dir_all(&home).expect("ros home");
        rt.block_on(async move {
            let _master = start_master(11311, &home).await;
            body("http://127.0.0.1:11311/".into(), home.clone()).await;
        });
    });
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(why)) => {
            let _ = h.join();
            unavailable(&why);
            return;
        }
        Err(_) => {}
    }
    // A hung peer or client fails the test instead of holding CI: the body (with its rosmaster
    // and rospy children, in their own namespace) gets this long (the longest body runs ≈ 20 s).
    let t0 = std::time::Instant::now();
    while !h.is_finished() {
        assert!(
            t0.elapsed() < BODY_LIMIT,
            "the ROS 1 test body did not finish within {BODY_LIMIT:?} (hung)"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Err(e) = h.join() {
        std::panic::resume_unwind(e);
    }
}

/// How long one test body may run before it counts as hung.
const BODY_LIMIT: Duration = Duration::from_secs(180);

fn client_config(master: &str) -> SawyerRos1Config {
    let mut c = SawyerRos1Config::new(master, "127.0.0.1");
    c.bind = "127.0.0.1".parse().unwrap();
    c.publish_rate_hz = Some(100);
    c.command_timeout_s = 0.2;
    c.stale_after = Duration::from_millis(200);
    c
}

async fn next_matching(
    client: &mut SawyerRos1Client,
    pred: impl Fn(&SawyerEvent) -> bool,
) -> Vec<SawyerEvent> {
    let mut seen = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < WAIT {
        if let Some(e) = client.next_event(Duration::from_millis(100)).await {
            seen.push(e);
            if pred(&e) {
                return seen;
            }
        }
    }
    panic!("event not seen within {WAIT:?}: {seen:?}");
}

#[test]
fn driver_against_a_rospy_intera_standin() {
    with_ros(|master, home| async move {
        let standin = python("intera_standin.py", &[], &master, &home);
        // The stand-in sets the parameters; retry until it has.
        let t0 = Instant::now();
        let mut client = loop {
            match SawyerRos1Client::connect(client_config(&master)).await {
                Ok(c) => break c,
                Err(e) if t0.elapsed() < Duration::from_secs(15) => {
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    let _ = e;
                }
                Err(e) => panic!("connect: {e}"),
            }
        };
        let s = client.robot_status().expect("a robot state");
        assert!(!s.enabled && !s.stopped, "{s:?}");
        // Enable by repetition until /robot/state confirms.
        client.enable().await.expect("enable");
        assert!(client.robot_status().unwrap().enabled);
        // Joint states consumed, the head joint dropped, arm joints selected by name.
        let mut joints = client.joint_states();
        tokio::time::timeout(WAIT, joints.wait_for(Option::is_some))
            .await
            .expect("joint states")
            .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        let j = client.latest().unwrap();
        let base = j.position[0];
        for (i, q) in j.position.iter().enumerate() {
            assert!((q - base - 0.1 * i as f64).abs() < 1e-9, "{:?}", j.position);
            assert!((j.velocity[i] - 0.01 * i as f64).abs() < 1e-12);
        }
        // Wait until the stand-in subscribes to our command topic, then 100 commands at 50 Hz.
        let t0 = Instant::now();
        while client.command_subscribers() == 0 {
            assert!(t0.elapsed() < WAIT, "the stand-in did not subscribe");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let mut sent = Vec::new();
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        for k in 0..100 {
            tick.tick().await;
            let v: [f64; 7] = std::array::from_fn(|i| (k as f64) * 1e-3 - (i as f64) * 0.1 / 3.0);
            client.send_velocity(v).await.expect("send");
            sent.push(v);
        }
        // Commands lapse: the stand-in holds after the latched 0.2 s timeout.
        tokio::time::sleep(Duration::from_millis(500)).await;
        // E-stop from the robot side: a second node publishes the button.
        let tester = Ros1Node::start(NodeConfig {
            name: "/tester".into(),
            master_uri: master.clone(),
            advertise_host: "127.0.0.1".into(),
            bind: "127.0.0.1".parse().unwrap(),
            tap: None,
        })
        .await
        .unwrap();
        let estop = tester
            .advertise::<UInt16>("/test/estop", false)
            .await
            .unwrap();
        let t0 = Instant::now();
        while estop.subscribers() == 0 {
            assert!(
                t0.elapsed() < WAIT,
                "the stand-in did not subscribe /test/estop"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        client.drain_events();
        estop.publish(&UInt16 { data: 1 });
        let ev = next_matching(&mut client, |e| matches!(e, SawyerEvent::Stopped { .. })).await;
        assert!(
            ev.contains(&SawyerEvent::Stopped {
                button: Button::Pressed,
                source: Source::User
            }),
            "{ev:?}"
        );
        assert!(matches!(
            client.send_velocity([0.0; 7]).await,
            Err(SawyerRos1Error::Refused("stopped"))
        ));
        assert!(matches!(
            client.reset().await,
            Err(SawyerRos1Error::Refused(_))
        ));
        estop.publish(&UInt16 { data: 3 });
        next_matching(&mut client, |e| {
            *e == SawyerEvent::EstopButton(Button::Released)
        })
        .await;
        client.reset().await.expect("reset after release");
        client.enable().await.expect("enable after reset");
        client.stop().await.expect("software stop");
        assert!(client.robot_status().unwrap().stopped);
        client.enable().await.expect("enable resets first");
        let stats = client.stats();
        println!("client stats: {stats:?}");
        assert!(stats.joint_states > 100, "{stats:?}");
        assert_eq!(stats.malformed, 0);
        client.shutdown().await;

        let out = standin.interrupt_and_output();
        let log: serde_json::Value = out
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .unwrap_or_else(|| panic!("no summary from the stand-in: {out:?}"));
        let received: Vec<String> = serde_json::from_value(log["commands"].clone()).unwrap();
        let expected: Vec<String> = sent
            .iter()
            .map(|v| {
                v.iter()
                    .flat_map(|x| x.to_le_bytes())
                    .map(|b| format!("{b:02x}"))
                    .collect()
            })
            .collect();
        assert_eq!(received.len(), 100, "commands received by rospy: {log}");
        assert_eq!(received, expected, "exact values");
        assert_eq!(log["names_ok"], true);
        assert_eq!(log["command_stamps_ok"], true);
        assert_eq!(log["timeout"], 0.2);
        assert_eq!(log["rate"], 100);
        assert!(log["holds"].as_u64().unwrap() >= 1, "timeout hold: {log}");
        assert!(log["enables"].as_u64().unwrap() >= 3);
        println!(
            "stand-in: holds {}, enables {}, resets {}, stops {}",
            log["holds"], log["enables"], log["resets"], log["stops"]
        );
    });
}

#[test]
fn the_driver_refuses_an_unsupported_intera_version() {
    with_ros(|master, home| async move {
        let _standin = python("intera_standin.py", &["--version", "5.2.1"], &master, &home);
        let t0 = Instant::now();
        loop {
            match SawyerRos1Client::connect(client_config(&master)).await {
                Err(SawyerRos1Error::Version { found, .. }) => {
                    assert_eq!(found, "5.2.1");
                    break;
                }
                Err(_) if t0.elapsed() < Duration::from_secs(15) => {
                    tokio::time::sleep(Duration::from_millis(200)).await
                }
                other => panic!("expected a version refusal, got {other:?}"),
            }
        }
    });
}

async fn emulator(master: &str) -> SawyerRos1Emulator {
    let mut cfg = SawyerRos1EmulatorConfig::new(master, "127.0.0.1");
    cfg.robot.start_enabled = false;
    SawyerRos1Emulator::start(cfg).await.expect("emulator")
}

#[test]
fn rospy_and_rostopic_read_and_command_our_emulator() {
    with_ros(|master, home| async move {
        let emu = emulator(&master).await;
        let probe = python("probe.py", &["3.0"], &master, &home);
        // rostopic echo of the latched state and hz of the joint states, concurrently.
        let mut echo = Command::new("timeout");
        echo.args(["10", "/usr/bin/rostopic", "echo", "-n", "1", "/robot/state"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        ros_env(&mut echo, &master, &home);
        let echo = echo.output().expect("rostopic echo");
        let echo_out = String::from_utf8_lossy(&echo.stdout);
        eprintln!("rostopic echo: {echo_out}");
        assert!(
            echo.status.success(),
            "{echo_out} {}",
            String::from_utf8_lossy(&echo.stderr)
        );
        assert!(
            echo_out.contains("homed: True") && echo_out.contains("estop_button: 0"),
            "{echo_out}"
        );
        let mut hz = Command::new("timeout");
        hz.args([
            "-s",
            "INT",
            "4",
            "/usr/bin/rostopic",
            "hz",
            "/robot/joint_states",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
        ros_env(&mut hz, &master, &home);
        let hz = hz.output().expect("rostopic hz");
        let hz_out = String::from_utf8_lossy(&hz.stdout);
        let rate: f64 = hz_out
            .lines()
            .filter_map(|l| l.trim().strip_prefix("average rate: "))
            .next_back()
            .and_then(|r| r.trim().parse().ok())
            .unwrap_or_else(|| panic!("no rate from rostopic hz: {hz_out}"));
        println!("rostopic hz /robot/joint_states: {rate:.2} Hz");
        assert!((rate - 100.0).abs() < 5.0, "{rate}");

        // The rospy probe enabled the robot and commanded j0 at +0.2 rad/s for 1 s.
        let t0 = Instant::now();
        while !probe_done(&probe) {
            assert!(t0.elapsed() < Duration::from_secs(20));
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let out = probe.interrupt_and_output();
        let log: serde_json::Value = out
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l).ok())
            .unwrap_or_else(|| panic!("no probe summary: {out:?}"));
        println!("probe: {log}");
        assert_eq!(log["enabled_seen"], true, "{log}");
        assert!(log["joint_states"].as_u64().unwrap() > 150, "{log}");
        assert_eq!(log["names"][0], "right_j0");
        assert_eq!(log["names"][7], "head_pan");
        let moved = log["j0_end"].as_f64().unwrap() - log["j0_start"].as_f64().unwrap();
        // 0.2 rad/s for 1 s, plus at most the 0.2 s timeout before the hold.
        assert!(
            (0.15..0.26).contains(&moved),
            "j0 moved {moved} rad under 0.2 rad/s for 1 s"
        );
        let st = emu.stats();
        assert!(st.commands >= 40, "{st:?}");
        assert!(
            st.timeouts >= 1,
            "the emulator held after the probe stopped: {st:?}"
        );
        assert!(emu.holding());
    });
}

fn probe_done(p: &Proc) -> bool {
    // The probe exits by itself after its duration.
    let pid = p.0.id();
    !std::path::Path::new(&format!("/proc/{pid}/status")).exists()
        || std::fs::read_to_string(format!("/proc/{pid}/status"))
            .is_ok_and(|s| s.contains("State:\tZ"))
}

#[test]
fn misbehaving_peers_give_typed_errors() {
    with_ros(|master, _home| async move {
        let _emu = emulator(&master).await;
        // 1. A subscriber with a wrong md5sum gets rospy's error header, then EOF.
        let v = ros1_node::ros_call(
            &_emu.api_uri(),
            "requestTopic",
            &[
                "/bad".into(),
                "/robot/joint_states".into(),
                Value::Array(vec![Value::Array(vec!["TCPROS".into()])]),
            ],
            None,
        )
        .await
        .unwrap();
        let a = v.as_array().unwrap();
        let port = a[2].as_int().unwrap();
        let mut s = tokio::net::TcpStream::connect(("127.0.0.1", port as u16))
            .await
            .unwrap();
        let h = ConnectionHeader::from_pairs([
            ("callerid", "/bad"),
            ("topic", "/robot/joint_states"),
            ("md5sum", "0123456789abcdef0123456789abcdef"),
            ("type", JointState::TYPE),
        ]);
        s.write_all(&h.encode()).await.unwrap();
        let mut buf = Vec::new();
        tokio::time::timeout(WAIT, s.read_to_end(&mut buf))
            .await
            .unwrap()
            .unwrap();
        let mut d = FrameDecoder::new(65536);
        d.extend(&buf);
        let reply = ConnectionHeader::decode(&d.next_frame().unwrap().unwrap()).unwrap();
        let err = reply.get("error").expect("an error header");
        assert!(err.contains("md5sum"), "{err}");

        // 2. Garbage instead of a header: the publisher refuses it and keeps serving.
        let mut s = tokio::net::TcpStream::connect(("127.0.0.1", port as u16))
            .await
            .unwrap();
        s.write_all(&[8, 0, 0, 0, 0xff, 0xfe, 1, 2, 3, 4, 5, 6])
            .await
            .unwrap();
        let mut buf = Vec::new();
        tokio::time::timeout(WAIT, s.read_to_end(&mut buf))
            .await
            .unwrap()
            .unwrap();
        assert!(String::from_utf8_lossy(&buf).contains("error="), "{buf:?}");

        // 3. A raw publisher that hangs mid-message, then one that sends an oversized frame:
        // the subscriber reports each link loss with its reason and never panics.
        let node = Ros1Node::start(NodeConfig {
            name: "/victim".into(),
            master_uri: master.clone(),
            advertise_host: "127.0.0.1".into(),
            bind: "127.0.0.1".parse().unwrap(),
            tap: None,
        })
        .await
        .unwrap();
        let mut events = node.take_events().unwrap();
        let mut rx = node.subscribe::<JointState>("/raw", 4).await.unwrap();
        let fake = FakePublisher::start().await;
        // Announce the fake publisher to the victim directly (what the master's
        // publisherUpdate does).
        ros1_node::ros_call(
            &node.api_uri(),
            "publisherUpdate",
            &[
                "/master".into(),
                "/raw".into(),
                Value::Array(vec![fake.uri.as_str().into()]),
            ],
            None,
        )
        .await
        .unwrap();
        let mut reasons = Vec::new();
        let t0 = Instant::now();
        while reasons.len() < 3 && t0.elapsed() < Duration::from_secs(15) {
            if let Ok(Some(NodeEvent::PublisherLost { reason, .. })) =
                tokio::time::timeout(Duration::from_millis(200), events.recv()).await
            {
                reasons.push(reason);
            }
        }
        println!("link losses: {reasons:#?}");
        assert!(
            reasons.iter().any(|r| r.contains("mid-message")),
            "{reasons:?}"
        );
        assert!(
            reasons.iter().any(|r| r.contains("exceeds the limit")),
            "{reasons:?}"
        );
        assert!(
            reasons.iter().any(|r| r.contains("md5sum mismatch")),
            "{reasons:?}"
        );
        // The one good message the fake sends before misbehaving was delivered.
        let m = rx.try_recv().expect("the good message");
        assert_eq!(JointState::decode(&m.body).unwrap().header.seq, 77);
    });
}

/// A TCPROS publisher that misbehaves in turn: one good message then a hang mid-message;
/// an oversized frame; a reply header with a wrong md5sum.
struct FakePublisher {
    uri: String,
    _tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl FakePublisher {
    async fn start() -> Self {
        use protocol::ros1::{http, xmlrpc};
        let xml = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let tcp = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let uri = format!("http://127.0.0.1:{}/", xml.local_addr().unwrap().port());
        let tcp_port = tcp.local_addr().unwrap().port();
        let xml_task = tokio::spawn(async move {
            loop {
                let Ok((mut s, _)) = xml.accept().await else {
                    return;
                };
                let mut d = http::HttpDecoder::new();
                let mut buf = [0u8; 4096];
                loop {
                    let n = s.read(&mut buf).await.unwrap_or(0);
                    d.extend(&buf[..n]);
                    if d.decode(n == 0).ok().flatten().is_some() || n == 0 {
                        break;
                    }
                }
                let reply = xmlrpc::ros_reply(
                    1,
                    "",
                    Value::Array(vec![
                        "TCPROS".into(),
                        "127.0.0.1".into(),
                        Value::Int(i32::from(tcp_port)),
                    ]),
                );
                let _ = s
                    .write_all(&http::encode_response(
                        200,
                        "OK",
                        &xmlrpc::encode_response(&reply),
                    ))
                    .await;
            }
        });
        let tcp_task = tokio::spawn(async move {
            let mut n = 0;
            loop {
                let Ok((mut s, _)) = tcp.accept().await else {
                    return;
                };
                let k = n;
                n += 1;
                tokio::spawn(async move {
                    let n = k;
                    let mut buf = [0u8; 4096];
                    let _ = s.read(&mut buf).await;
                    let md5 = if n == 2 {
                        "ffffffffffffffffffffffffffffffff"
                    } else {
                        JointState::MD5SUM
                    };
                    let h = ConnectionHeader::from_pairs([
                        ("callerid", "/fake"),
                        ("md5sum", md5),
                        ("type", JointState::TYPE),
                    ]);
                    let _ = s.write_all(&h.encode()).await;
                    match n {
                        0 => {
                            let mut f = Vec::new();
                            protocol::ros1::tcpros::encode_frame(
                                &JointState {
                                    header: protocol::ros1::msg::Header {
                                        seq: 77,
                                        ..Default::default()
                                    },
                                    ..Default::default()
                                },
                                &mut f,
                            );
                            let _ = s.write_all(&f).await;
                            // Half a frame, then silence.
                            let _ = s.write_all(&[200, 0, 0, 0, 1, 2, 3]).await;
                            tokio::time::sleep(Duration::from_secs(30)).await;
                        }
                        1 => {
                            let _ = s.write_all(&u32::MAX.to_le_bytes()).await;
                            tokio::time::sleep(Duration::from_secs(30)).await;
                        }
                        _ => tokio::time::sleep(Duration::from_secs(30)).await,
                    }
                });
            }
        });
        Self {
            uri,
            _tasks: vec![xml_task, tcp_task],
        }
    }
}

#[test]
fn a_master_restart_is_reported_and_survived() {
    if let Some(why) = ros_missing() {
        unavailable(&why);
        return;
    }
    // Its own master on another port, killed and restarted under the running emulator and
    // client.
    with_ros(|_master, home| async move {
        let master = "http://127.0.0.1:11411/".to_owned();
        let m1 = start_master(11411, &home).await;
        let emu = emulator(&master).await;
        let mut client = SawyerRos1Client::connect(client_config(&master))
            .await
            .expect("connect");
        drop(m1);
        let ev = next_matching(&mut client, |e| *e == SawyerEvent::LinkLost).await;
        println!("after the master died: {ev:?}");
        let _m2 = start_master(11411, &home).await;
        next_matching(&mut client, |e| *e == SawyerEvent::LinkRestored).await;
        // Both nodes registered again: a fresh rospy-free check through the new master.
        let pubs = ros1_node::ros_call(&master, "getSystemState", &["/t".into()], None)
            .await
            .unwrap();
        let text = format!("{pubs:?}");
        assert!(
            text.contains("/robot/joint_states") && text.contains("/hrc_bridge"),
            "{text}"
        );
        drop(emu);
    });
}

#[test]
fn genpy_regenerates_the_golden_bytes() {
    if let Some(why) = ros_missing() {
        unavailable(&why);
        return;
    }
    let out = Command::new(PY)
        .arg(repo_root().join("scripts/peers/ros1/golden.py"))
        .env("PYTHONPATH", python_path())
        .output()
        .expect("golden.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fresh = String::from_utf8_lossy(&out.stdout);
    let checked_in =
        std::fs::read_to_string(repo_root().join("protocol/tests/data/ros1_golden.txt")).unwrap();
    let body: Vec<&str> = checked_in.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(fresh.lines().collect::<Vec<_>>(), body);
    let _ = RosMessage::to_bytes(&UInt16 { data: 1 });
}

/// p50 / p99 / max of `v` (µs), as text.
fn percentiles_us(v: &mut [u64]) -> String {
    v.sort_unstable();
    let at = |q: f64| {
        v.get(((v.len() - 1) as f64 * q) as usize)
            .copied()
            .unwrap_or(0) as f64
            / 1e3
    };
    format!(
        "p50 {:7.1} µs  p99 {:7.1} µs  max {:7.1} µs",
        at(0.5),
        at(0.99),
        at(1.0)
    )
}

/// Sends `n` velocity commands at 50 Hz through `send` and returns, for each, the time from
/// the send to the emulator applying it (ns, one host's monotonic clock). First it sends until
/// one is applied (a ROS publisher drops messages until the subscriber's TCPROS link is up).
async fn command_latencies<F, Fut>(n: usize, send: F, applied: impl Fn() -> Option<u64>) -> Vec<u64>
where
    F: Fn([f64; 7]) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let t0 = Instant::now();
    while applied().is_none() {
        assert!(t0.elapsed() < WAIT, "no command applied within {WAIT:?}");
        send([0.0; 7]).await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let before = applied();
        let t0 = drivers::clock::monotonic_ns();
        send([0.01 * ((i % 2) as f64), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).await;
        // The emulator stamps the arrival itself, so the coarse polling (tokio's 1 ms timer)
        // does not enter the figure; no spinning that would starve the node's tasks. 150 ms is
        // within the robot's 0.2 s command timeout (which would clear the stamp).
        let sent = Instant::now();
        loop {
            tokio::time::sleep(Duration::from_millis(1)).await;
            match applied() {
                Some(t) if Some(t) != before => {
                    out.push(t.saturating_sub(t0));
                    break;
                }
                _ => assert!(
                    sent.elapsed() < Duration::from_millis(150),
                    "command {i} not applied within 150 ms"
                ),
            }
        }
        tokio::time::sleep(Duration::from_millis(20).saturating_sub(sent.elapsed())).await;
    }
    out
}

/// Issue 15 item 7 (a first measurement, not a bound): the command latency of our ROS 1 client
/// to our ROS 1 emulator through a real rosmaster, next to the UDP client to the UDP emulator on
/// the same host, and the joint-state latency (robot stamp → client). Printed for
/// `docs/benchmarks.md`; asserts only that every command arrived.
#[test]
fn command_latency_over_ros1_next_to_udp() {
    with_ros(|master, _home| async move {
        const N: usize = 150;
        let mut cfg = SawyerRos1EmulatorConfig::new(&master, "127.0.0.1");
        cfg.robot.start_enabled = true;
        let emu = std::sync::Arc::new(SawyerRos1Emulator::start(cfg).await.expect("emulator"));
        let client = std::sync::Arc::new(
            SawyerRos1Client::connect(client_config(&master))
                .await
                .expect("connect"),
        );
        let c = std::sync::Arc::clone(&client);
        let e = std::sync::Arc::clone(&emu);
        let mut ros = command_latencies(
            N,
            move |v| {
                let c = std::sync::Arc::clone(&c);
                async move {
                    c.send_velocity(v).await.expect("send over ROS 1");
                }
            },
            move || e.last_command_mono_ns(),
        )
        .await;
        let mut joint_age: Vec<u64> = Vec::new();
        let mut js = client.joint_states();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(2) {
            if js.changed().await.is_err() {
                break;
            }
            if let Some(s) = *js.borrow_and_update() {
                joint_age.push(s.mono_ns.saturating_sub(s.sent_mono_ns));
            }
        }

        let udp_emu =
            drivers::sawyer::SawyerEmulator::start(drivers::sawyer::SawyerEmulatorConfig {
                start_enabled: true,
                ..Default::default()
            })
            .await
            .expect("udp emulator");
        let udp = std::sync::Arc::new(
            drivers::sawyer::SawyerClient::connect(drivers::sawyer::SawyerClientConfig::new(
                udp_emu.addr(),
            ))
            .await
            .expect("udp client"),
        );
        let udp_emu = std::sync::Arc::new(udp_emu);
        let c = std::sync::Arc::clone(&udp);
        let e = std::sync::Arc::clone(&udp_emu);
        let mut udp_lat = command_latencies(
            N,
            move |v| {
                let c = std::sync::Arc::clone(&c);
                async move {
                    c.send_velocity(v).await.expect("send over UDP");
                }
            },
            move || e.last_command_mono_ns(),
        )
        .await;
        assert_eq!(ros.len(), N);
        assert_eq!(udp_lat.len(), N);
        assert!(
            joint_age.len() > 100,
            "{} joint states in 2 s",
            joint_age.len()
        );
        println!("latency (this host, {N} commands each):");
        println!(
            "  command → robot, ROS 1 (TCPROS via rosmaster): {}",
            percentiles_us(&mut ros)
        );
        println!(
            "  command → robot, UDP:                           {}",
            percentiles_us(&mut udp_lat)
        );
        println!(
            "  joint state → client, ROS 1 (wall stamp):       {}",
            percentiles_us(&mut joint_age)
        );
    });
}

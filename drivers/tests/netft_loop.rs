//! Net F/T driver against the emulator on 127.0.0.1 with ephemeral ports.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

use drivers::netft::driver::{read_calinfo_tcp, read_ft_tcp, read_settings_http};
use drivers::netft::{
    CalibrationFrom, ConstantWrench, FaultConfig, NetFtDriver, NetFtDriverConfig, NetFtEmulator,
    NetFtEmulatorConfig, SensorModel, SharedWrench,
};
use protocol::netft::rdt::{self, RdtCommand, RdtRequest, SampleCount, StatusSeverity};
use protocol::netft::tcp::SysCommands;
use protocol::netft::{ForceUnit, TorqueUnit};
use tokio::net::UdpSocket;
use tokio::time::sleep;

const LOCALHOST: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
/// The wrench the emulator reports in most tests: N and N·m.
const WRENCH: [f64; 6] = [1.5, -2.0, 9.81, 0.1, -0.2, 0.3];

/// Exact sensor: no filter, no noise.
fn exact_model() -> SensorModel {
    SensorModel {
        filter_cutoff_hz: 0.0,
        ..SensorModel::default()
    }
}

fn emulator_config() -> NetFtEmulatorConfig {
    NetFtEmulatorConfig {
        sensor: exact_model(),
        ..NetFtEmulatorConfig::default()
    }
}

fn driver_config(emu: &NetFtEmulator) -> NetFtDriverConfig {
    NetFtDriverConfig {
        rdt_port: emu.rdt_addr().port(),
        tcp_port: emu.tcp_addr().port(),
        http_port: emu.http_addr().port(),
        local_addr: SocketAddr::new(LOCALHOST, 0),
        restart_timeout: Duration::from_millis(300),
        ..NetFtDriverConfig::new(LOCALHOST)
    }
}

fn assert_wrench(got: &protocol::netft::Wrench, want: &[f64; 6], tol: f64) {
    let g = [
        got.force_n[0],
        got.force_n[1],
        got.force_n[2],
        got.torque_nm[0],
        got.torque_nm[1],
        got.torque_nm[2],
    ];
    for (axis, (g, w)) in g.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= tol, "axis {axis}: got {g}, want {w}");
    }
}

async fn wait_records(driver: &NetFtDriver, n: u64) {
    for _ in 0..400 {
        if driver.stats().records >= n {
            return;
        }
        sleep(Duration::from_millis(5)).await;
    }
    panic!("only {} records arrived", driver.stats().records);
}

#[tokio::test]
async fn calibration_from_tcp_and_http_and_scaled_values() {
    // Torque in N-mm with 1000 counts per N-mm: checks the unit conversion, not just 1e6.
    let config = NetFtEmulatorConfig {
        torque_unit: TorqueUnit::NMm,
        sensor: SensorModel {
            counts_per_torque: 1000,
            ..exact_model()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let timeout = Duration::from_secs(1);

    let cal = read_calinfo_tcp(emu.tcp_addr(), timeout).await.unwrap();
    assert_eq!(cal.force_unit, ForceUnit::N);
    assert_eq!(cal.torque_unit, TorqueUnit::NMm);
    assert_eq!(
        (cal.counts_per_force, cal.counts_per_torque),
        (1_000_000, 1000)
    );
    let xml = read_settings_http(emu.http_addr(), timeout).await.unwrap();
    assert_eq!(
        (xml.counts_per_force, xml.counts_per_torque),
        (1_000_000, 1000)
    );
    assert_eq!(xml.torque_unit, TorqueUnit::NMm);
    assert_eq!(xml.rdt_rate_hz, Some(1000));

    // READFT: 16-bit counts are the 32-bit counts over the scale factor (4000).
    let ft = read_ft_tcp(emu.tcp_addr(), SysCommands::default(), timeout)
        .await
        .unwrap();
    assert_eq!(ft.counts, [375, -500, 2452, 25, -50, 75]);
    assert_eq!(ft.status, 0);

    // netftcalapi.xml carries the same counts per unit.
    let body = drivers::netft::http::get(emu.http_addr(), "/netftcalapi.xml", timeout)
        .await
        .unwrap();
    let calxml = protocol::netft::NetFtCalibrationXml::parse_bytes(&body).unwrap();
    assert_eq!(
        (calxml.counts_per_force, calxml.counts_per_torque),
        (1_000_000, 1000)
    );
    assert_eq!(calxml.serial, "EMU-0001");

    for from in [CalibrationFrom::Tcp, CalibrationFrom::Http] {
        let mut driver = NetFtDriver::connect(NetFtDriverConfig {
            calibration: from,
            ..driver_config(&emu)
        })
        .await
        .unwrap();
        let cal = driver.calibration();
        assert_eq!(cal.counts_per_torque, 1000.0, "{from:?}");
        assert_eq!(cal.torque_unit, TorqueUnit::NMm, "{from:?}");
        let s = driver.next_sample().await.unwrap();
        // 0.3 N·m = 300 N-mm = 300 000 counts.
        assert_eq!(
            s.counts,
            [1_500_000, -2_000_000, 9_810_000, 100_000, -200_000, 300_000]
        );
        assert_wrench(&s.wrench, &WRENCH, 1e-9);
        assert_eq!(s.severity(), StatusSeverity::Healthy);
        driver.close().await.unwrap();
    }

    // READFT with the bias bit: the device zeroes itself, RDT then reports zero counts too.
    let ft = read_ft_tcp(emu.tcp_addr(), SysCommands(SysCommands::BIAS), timeout)
        .await
        .unwrap();
    assert_eq!(ft.counts, [0; 6]);
    let mut driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    assert_eq!(driver.next_sample().await.unwrap().counts, [0; 6]);
    driver.close().await.unwrap();
}

#[tokio::test]
async fn rate_set_through_comm_cgi() {
    let emu = NetFtEmulator::start(emulator_config(), Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(NetFtDriverConfig {
        rdt_rate_hz: Some(200),
        ..driver_config(&emu)
    })
    .await
    .unwrap();
    assert_eq!(emu.rdt_rate_hz(), 200);
    sleep(Duration::from_millis(500)).await;
    let n = driver.stats().records;
    assert!((80..=120).contains(&n), "{n} records in 0.5 s at 200 Hz");
    driver.close().await.unwrap();
    let bad =
        drivers::netft::driver::set_rdt_rate_http(emu.http_addr(), 9000, Duration::from_secs(1))
            .await;
    assert!(bad.is_err());
}

#[tokio::test]
async fn software_bias_device_bias_and_latch() {
    let wrench = SharedWrench::new(WRENCH);
    let config = NetFtEmulatorConfig {
        sensor: SensorModel {
            threshold: Some([50.0, 50.0, 50.0, 2.0, 2.0, 2.0]),
            ..exact_model()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(wrench.clone()))
        .await
        .unwrap();
    let mut driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    wait_records(&driver, 5).await;

    // Software bias: the current reading becomes zero, later changes show on top of it.
    driver.bias().unwrap();
    sleep(Duration::from_millis(20)).await;
    let s = driver.next_sample().await.unwrap();
    assert_wrench(&s.wrench, &[0.0; 6], 1e-9);
    wrench.set([2.5, -2.0, 9.81, 0.1, -0.2, 0.3]);
    sleep(Duration::from_millis(20)).await;
    let s = driver.next_sample().await.unwrap();
    assert_wrench(&s.wrench, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-9);
    driver.clear_bias().unwrap();
    sleep(Duration::from_millis(20)).await;
    let s = driver.next_sample().await.unwrap();
    assert_wrench(&s.wrench, &[2.5, -2.0, 9.81, 0.1, -0.2, 0.3], 1e-9);

    // Device bias (0x42): the emulator zeroes its counts; the driver restarts the stream.
    driver.device_bias().unwrap();
    sleep(Duration::from_millis(50)).await;
    let s = driver.next_sample().await.unwrap();
    assert_eq!(s.counts, [0; 6]);
    let cmds: Vec<RdtCommand> = emu.requests().iter().map(|r| r.request.command).collect();
    let pos = cmds
        .iter()
        .position(|c| *c == RdtCommand::SetSoftwareBias)
        .unwrap();
    assert_eq!(cmds.get(pos + 1), Some(&RdtCommand::StartRealtime));

    // Threshold latch: exceed 2 N·m once; the latch warning stays until reset.
    wrench.set([2.5, -2.0, 9.81, 2.5, -0.2, 0.3]);
    sleep(Duration::from_millis(20)).await;
    wrench.set([2.5, -2.0, 9.81, 0.1, -0.2, 0.3]);
    sleep(Duration::from_millis(20)).await;
    let s = driver.next_sample().await.unwrap();
    assert_eq!(s.severity(), StatusSeverity::Warning);
    assert_eq!(s.status.0, 0x8001_0000);
    driver.reset_latch().unwrap();
    sleep(Duration::from_millis(50)).await;
    let s = driver.next_sample().await.unwrap();
    assert_eq!(s.severity(), StatusSeverity::Healthy);
    assert!(driver.stats().status_warnings > 0);
    driver.close().await.unwrap();
}

#[tokio::test]
async fn lost_records_counted_under_injected_drops() {
    let config = NetFtEmulatorConfig {
        faults: FaultConfig {
            drop_probability: 0.05,
            seed: 11,
            ..FaultConfig::default()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    sleep(Duration::from_millis(800)).await;
    let latest = driver.subscribe();
    let stats = driver.close().await.unwrap();
    let last = latest.borrow().unwrap().rdt_sequence;
    let dropped_before_last = emu
        .dropped_sequences()
        .iter()
        .filter(|&&s| s < last)
        .count() as u64;
    assert!(dropped_before_last > 10, "{dropped_before_last}");
    assert_eq!(stats.streams, 1);
    assert_eq!(stats.lost, dropped_before_last);
    assert_eq!(stats.records + stats.lost, u64::from(last));
    assert_eq!(stats.restarts, 0);
}

#[tokio::test]
async fn duplicates_and_delays_are_not_published_twice() {
    let config = NetFtEmulatorConfig {
        faults: FaultConfig {
            duplicate_probability: 0.05,
            delay_probability: 0.02,
            delay: Duration::from_millis(5),
            seed: 5,
            ..FaultConfig::default()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    sleep(Duration::from_millis(500)).await;
    let stats = driver.stats();
    driver.close().await.unwrap();
    let e = emu.stats();
    assert!(
        e.datagrams_duplicated > 5 && e.datagrams_delayed > 2,
        "{e:?}"
    );
    assert!(
        stats.duplicates_or_reordered >= e.datagrams_duplicated,
        "{stats:?} {e:?}"
    );
}

#[tokio::test]
async fn restarts_after_a_stall() {
    let config = NetFtEmulatorConfig {
        faults: FaultConfig {
            stall_after: Some(100),
            ..FaultConfig::default()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(NetFtDriverConfig {
        restart_timeout: Duration::from_millis(60),
        ..driver_config(&emu)
    })
    .await
    .unwrap();
    sleep(Duration::from_millis(400)).await;
    let latest = driver.subscribe();
    let stats = driver.close().await.unwrap();
    let last = latest.borrow().unwrap();
    assert_eq!(emu.stats().stalls, 1);
    // One restart for the stall (a loaded host may add a spurious one; each is a new stream).
    assert!(stats.restarts >= 1, "{stats:?}");
    assert_eq!(stats.starts_sent, stats.restarts + 1);
    assert_eq!(stats.streams, stats.starts_sent);
    assert_eq!(emu.stats().streams_started, stats.starts_sent);
    assert_eq!(stats.lost, 0);
    // The second stream is running: sequence restarted at 1 and advanced well past it.
    assert!(last.rdt_sequence > 50 && u64::from(last.rdt_sequence) < stats.records);
}

#[tokio::test]
async fn garbage_datagrams_counted_and_skipped() {
    let config = NetFtEmulatorConfig {
        faults: FaultConfig {
            garbage_probability: 0.1,
            seed: 2,
            ..FaultConfig::default()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    // Datagrams from a stranger are ignored, not decoded.
    let stranger = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let record = [0u8; rdt::RECORD_LEN];
    for _ in 0..3 {
        stranger
            .send_to(&record, driver.local_addr().unwrap())
            .await
            .unwrap();
    }
    sleep(Duration::from_millis(400)).await;
    emu.set_faults(FaultConfig::default());
    sleep(Duration::from_millis(50)).await;
    let stats = driver.stats();
    driver.close().await.unwrap();
    let e = emu.stats();
    assert!(e.garbage_sent > 10, "{e:?}");
    assert_eq!(stats.malformed, e.garbage_sent);
    assert_eq!(stats.foreign, 3);
    assert_eq!(stats.lost, 0);
    assert_eq!(stats.status_errors, 0);
}

#[tokio::test]
async fn stop_sent_on_close_and_on_drop() {
    let emu = NetFtEmulator::start(emulator_config(), Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    wait_records(&driver, 3).await;
    driver.close().await.unwrap();
    sleep(Duration::from_millis(30)).await;
    let log = emu.requests();
    assert_eq!(
        log.first().unwrap().request.command,
        RdtCommand::StartRealtime
    );
    assert_eq!(
        log.first().unwrap().request.sample_count,
        SampleCount::Infinite
    );
    assert_eq!(log.last().unwrap().request.command, RdtCommand::Stop);
    let sent = emu.stats().records_sent;
    sleep(Duration::from_millis(50)).await;
    assert_eq!(emu.stats().records_sent, sent, "the stream stopped");

    let driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    wait_records(&driver, 3).await;
    let n = emu.requests().len();
    drop(driver);
    sleep(Duration::from_millis(30)).await;
    let log = emu.requests();
    assert_eq!(log.len(), n + 1);
    assert_eq!(log.last().unwrap().request.command, RdtCommand::Stop);
}

#[tokio::test]
async fn buffered_counted_and_extended_streams() {
    let emu = NetFtEmulator::start(emulator_config(), Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    // Buffered mode: 10 records per datagram, all accepted by the driver.
    let driver = NetFtDriver::connect(NetFtDriverConfig {
        buffered: true,
        ..driver_config(&emu)
    })
    .await
    .unwrap();
    sleep(Duration::from_millis(300)).await;
    let stats = driver.stats();
    driver.close().await.unwrap();
    let e = emu.stats();
    assert!(stats.records >= 200, "{stats:?}");
    assert_eq!(stats.lost, 0);
    assert_eq!(e.records_sent, 10 * e.datagrams_sent);

    // A counted request gets exactly N records numbered 1..=N.
    let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let (req, len) =
        RdtRequest::new(RdtCommand::StartRealtime, SampleCount::from_wire(5)).to_bytes();
    client.send_to(&req[..len], emu.rdt_addr()).await.unwrap();
    let mut buf = [0u8; 2048];
    let mut seqs = Vec::new();
    while let Ok(Ok(n)) =
        tokio::time::timeout(Duration::from_millis(100), client.recv(&mut buf)).await
    {
        for r in rdt::decode_datagram(&buf[..n]).unwrap() {
            seqs.push(r.rdt_sequence);
        }
    }
    assert_eq!(seqs, vec![1, 2, 3, 4, 5]);

    // The extended request sends the stream to another address.
    let listener = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut ext = RdtRequest::new(RdtCommand::StartRealtime, SampleCount::from_wire(3));
    let to = listener.local_addr().unwrap();
    ext.destination = Some(rdt::RdtDestination {
        address: Ipv4Addr::LOCALHOST,
        port: to.port(),
    });
    let (req, len) = ext.to_bytes();
    client.send_to(&req[..len], emu.rdt_addr()).await.unwrap();
    let mut got = 0;
    while let Ok(Ok(n)) =
        tokio::time::timeout(Duration::from_millis(100), listener.recv(&mut buf)).await
    {
        got += rdt::decode_datagram(&buf[..n]).unwrap().len();
    }
    assert_eq!(got, 3);
    assert!(
        tokio::time::timeout(Duration::from_millis(30), client.recv(&mut buf))
            .await
            .is_err(),
        "nothing to the requester"
    );
}

#[tokio::test]
async fn status_faults_and_filter_reach_the_driver() {
    let wrench = SharedWrench::new([0.0; 6]);
    let config = NetFtEmulatorConfig {
        sensor: SensorModel {
            filter_cutoff_hz: 73.0,
            ..SensorModel::default()
        },
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(wrench.clone()))
        .await
        .unwrap();
    let mut driver = NetFtDriver::connect(driver_config(&emu)).await.unwrap();
    wait_records(&driver, 3).await;
    // A 10 N step through the 73 Hz first-order filter: in the records the emulator sent, the
    // remaining error shrinks by exp(-2π·73 Hz·1 ms) = 0.632 per record at 1000 Hz.
    wrench.set([0.0, 0.0, 10.0, 0.0, 0.0, 0.0]);
    sleep(Duration::from_millis(60)).await;
    let fz: Vec<f64> = emu
        .sent_records()
        .iter()
        .map(|r| f64::from(r.counts[2]) / 1e6)
        .skip_while(|&f| f == 0.0)
        .take(6)
        .collect();
    assert_eq!(fz.len(), 6);
    let decay = (-std::f64::consts::TAU * 73.0 / 1000.0).exp();
    assert!(
        fz[0] <= 10.0 * (1.0 - decay) + 1e-6,
        "first filtered value {}",
        fz[0]
    );
    for w in fz.windows(2) {
        let ratio = (10.0 - w[1]) / (10.0 - w[0]);
        assert!((ratio - decay).abs() < 1e-5, "{fz:?}");
    }
    let s = driver.next_sample().await.unwrap();
    assert!((s.wrench.force_n[2] - 10.0).abs() < 1e-3, "{:?}", s.wrench);

    emu.set_injected_status(0x0000_0004);
    sleep(Duration::from_millis(20)).await;
    let s = driver.next_sample().await.unwrap();
    assert_eq!(s.severity(), StatusSeverity::Error);
    assert_eq!(
        s.faults().collect::<Vec<_>>(),
        vec![
            protocol::netft::rdt::StatusFault::ErrorSummary,
            protocol::netft::rdt::StatusFault::InternalTemperature
        ]
    );
    assert!(driver.stats().status_errors > 0);
    driver.close().await.unwrap();
}

/// Figure, not pass/fail beyond consistency: records lost at 7000 Hz for 2 s on loopback.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn loss_at_7000_hz_on_loopback() {
    let config = NetFtEmulatorConfig {
        rdt_rate_hz: 7000,
        ..emulator_config()
    };
    let emu = NetFtEmulator::start(config, Box::new(ConstantWrench(WRENCH)))
        .await
        .unwrap();
    let driver = NetFtDriver::connect(NetFtDriverConfig {
        restart_timeout: Duration::from_millis(200),
        ..driver_config(&emu)
    })
    .await
    .unwrap();
    sleep(Duration::from_secs(2)).await;
    let stats = driver.stats();
    let last = driver.latest().unwrap().rdt_sequence;
    driver.close().await.unwrap();
    println!(
        "7000 Hz for 2 s: {} records received, {} lost, {} restarts, emulator sent {}",
        stats.records,
        stats.lost,
        stats.restarts,
        emu.stats().records_sent
    );
    assert!(stats.records > 7000, "{stats:?}");
    if stats.streams == 1 {
        assert_eq!(stats.records + stats.lost, u64::from(last));
    }
}

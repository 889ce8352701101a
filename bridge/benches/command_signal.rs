//! The transport RT cycle's compute time with the two ways of telling the command sender that a
//! command is ready (issue 13 item 4): tokio's `Notify::notify_one` (the design before, a task
//! awaiting it on a 2-worker runtime) and `bridge::rt::Waker` (now: `Thread::unpark` of a
//! parked sender thread). Each cycle runs paper B's controller step, publishes the command into
//! a latest-value slot and signals; the sender then reads the slot and sends a datagram to
//! localhost. The two variants alternate in blocks in one process, so they share the machine's
//! load. Prints the percentiles of the cycle's compute time (step + publish + signal).
//!
//! `cargo bench -p bridge --bench command_signal` (about 25 s).

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use bridge::rt::{SlotWriter, Waker, latest_value};
use controllers::model::Joints;
use controllers::transport::{TransportController, TransportInput, TransportParams};
use hdrhistogram::Histogram;

/// Cycles per block and blocks per variant (1 kHz: 2 s a block).
const CYCLES: usize = 2_000;
const BLOCKS: usize = 5;
const PERIOD: Duration = Duration::from_millis(1);

fn input(p: &TransportParams, k: usize) -> TransportInput {
    let s = (k as f64 * 0.01).sin();
    TransportInput {
        dt: 0.02,
        q: Joints::from(p.q0),
        dq: Joints::from([0.01 * s, -0.02, 0.03, 0.01, -0.01, 0.02, 0.01]),
        wrench: [3.0 + s, -2.0, 0.5, 0.0, 0.0, 0.3],
        wrench_seq: Some(k as u64),
    }
}

fn sink() -> (UdpSocket, std::net::SocketAddr) {
    let rx = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let addr = rx.local_addr().expect("addr");
    (rx, addr)
}

/// The RT side of one block: `CYCLES` controller steps at 1 kHz, each publishing its command
/// and calling `signal`; records each cycle's compute time.
fn rt_cycles(h: &mut Histogram<u64>, w: &mut SlotWriter<[f64; 7]>, mut signal: impl FnMut()) {
    let p = TransportParams::default();
    let mut ctl = TransportController::new(p);
    let mut next = Instant::now() + PERIOD;
    for k in 0..CYCLES {
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        next += PERIOD;
        let t0 = Instant::now();
        let out = ctl.step(&input(&p, k));
        w.publish(k as u64, out.dq_command.into());
        signal();
        let _ = h.record(t0.elapsed().as_nanos() as u64);
    }
}

/// One block with the sender woken through tokio's `Notify`.
fn block_notify(rt: &tokio::runtime::Runtime, h: &mut Histogram<u64>) {
    let (mut w, mut r) = latest_value::<[f64; 7]>();
    let notify = Arc::new(tokio::sync::Notify::new());
    let done = Arc::new(AtomicBool::new(false));
    let (_rx, to) = sink();
    let task = {
        let notify = Arc::clone(&notify);
        let done = Arc::clone(&done);
        rt.spawn(async move {
            let tx = tokio::net::UdpSocket::bind("127.0.0.1:0")
                .await
                .expect("bind");
            while !done.load(Ordering::Relaxed) {
                notify.notified().await;
                let cmd = r.latest().value;
                let _ = tx.send_to(&cmd[0].to_le_bytes(), to).await;
            }
        })
    };
    rt_cycles(h, &mut w, || notify.notify_one());
    done.store(true, Ordering::Relaxed);
    notify.notify_one();
    let _ = rt.block_on(task);
}

/// One block with the sender parked and woken by `bridge::rt::Waker`.
fn block_waker(h: &mut Histogram<u64>) {
    let (mut w, mut r) = latest_value::<[f64; 7]>();
    let done = Arc::new(AtomicBool::new(false));
    let (_rx, to) = sink();
    let sender = {
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let tx = UdpSocket::bind("127.0.0.1:0").expect("bind");
            while !done.load(Ordering::Relaxed) {
                std::thread::park();
                let cmd = r.latest().value;
                let _ = tx.send_to(&cmd[0].to_le_bytes(), to);
            }
        })
    };
    let waker = Waker::new(sender.thread().clone());
    rt_cycles(h, &mut w, || waker.wake());
    done.store(true, Ordering::Relaxed);
    waker.wake();
    let _ = sender.join();
}

fn line(name: &str, h: &Histogram<u64>) {
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{name:<28} n {:>6}  p50 {:>7.1} µs  p99 {:>7.1} µs  p99.9 {:>7.1} µs  max {:>8.1} µs",
        h.len(),
        us(0.5),
        us(0.99),
        us(0.999),
        h.max() as f64 / 1e3
    );
}

fn main() {
    // `cargo test --benches` runs this binary with `--bench` absent: keep that pass short.
    if !std::env::args().any(|a| a == "--bench") {
        println!("command_signal: run with `cargo bench -p bridge --bench command_signal`");
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    let mut notify = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("histogram");
    let mut waker = notify.clone();
    for _ in 0..BLOCKS {
        block_notify(&rt, &mut notify);
        block_waker(&mut waker);
    }
    println!(
        "transport cycle compute (controller step + publish + signal), 1 kHz, alternating blocks:"
    );
    line("tokio Notify (before)", &notify);
    line("rt::Waker / unpark (now)", &waker);
}

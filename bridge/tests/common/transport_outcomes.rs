//! Assertions shared by the transport scenario tests (UDP on the host, CAN in the VM):
//! `#[path = "common/transport_outcomes.rs"] mod transport_outcomes;`.

use bridge::experiment::transport::demo::DemoReport;

/// Every outcome of the demo's table was met.
pub fn assert_passed(report: &DemoReport) {
    let failed: Vec<_> = report.outcomes.iter().filter(|o| !o.pass).collect();
    assert!(failed.is_empty(), "outcomes not met: {failed:#?}");
}

/// The run met its outcomes and ended on the stale F/T input the stall caused, with the
/// detection and at-rest times measured.
pub fn assert_stall_stopped(report: &DemoReport) {
    assert_passed(report);
    assert!(
        report.stop_reason.contains("stale_input") && report.stop_reason.contains("ForceTorque"),
        "stop: {}",
        report.stop_reason
    );
    assert!(
        report.figures.stall_detected_ms.is_some() && report.figures.stall_at_rest_ms.is_some()
    );
}

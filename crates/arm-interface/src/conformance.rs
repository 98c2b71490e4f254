//! The shared `Arm` suite: what every [`Arm`] must do as seen through the trait (request ids,
//! the request in effect, refusals and progress naming their request, the admission policy's
//! answers), written once and run on [`crate::FakeArm`] here and on the CANopen controller
//! with scripted drives in the driver's tests. It returns errors instead of panicking so it
//! can live in the library and serve other backends too.

use std::time::Duration;

use arm_model::{Joints, Payload};

use crate::{
    Arm, ArmError, ArmState, JointSet, Phase, RequestId, StopReason, TeachParams, Trajectory,
    TrajectoryPoint,
};

/// An arm under test and a way to let its control loop run.
pub trait Rig {
    /// The arm: offline, at rest, within its limits, on a healthy bus. A rig with joints that
    /// have no position reference after bring-up (incremental encoders) is checked to refuse
    /// `Enable` until `Home`; one with absolute encoders only, to enable after a moot `Home`.
    fn arm(&self) -> &dyn Arm;
    /// Let one control cycle pass.
    fn cycle(&mut self);
    /// The arm's control period, which a trajectory for it must have.
    fn period(&self) -> Duration;
}

/// One check of the suite failed.
#[derive(Debug, thiserror::Error)]
#[error("arm check `{check}` failed: {detail}")]
pub struct ConformanceError {
    /// Name of the failed check.
    pub check: &'static str,
    /// What was expected and what was seen.
    pub detail: String,
}

/// A check on a fresh rig.
pub type Check = fn(&mut dyn Rig) -> Result<(), String>;

/// Every check, by name.
pub const CHECKS: [(&str, Check); 13] = [
    ("ids increase in the order requests are made", ids_increase),
    (
        "an admitted request is the one in effect",
        admitted_in_effect,
    ),
    ("a refusal names its request", refusal_names_request),
    (
        "a trajectory's progress names its request",
        progress_names_request,
    ),
    (
        "a trajectory away from the pose is refused",
        far_start_refused,
    ),
    ("a quick stop needs a reset", quick_stop_needs_reset),
    (
        "a quick stop before bring-up resets to offline",
        stop_before_bring_up,
    ),
    (
        "bad teach parameters are refused at the call",
        teach_params_at_call,
    ),
    ("a moot request is not a refusal", moot_is_not_refused),
    (
        "enable is refused until every joint is referenced",
        referenced_before_enable,
    ),
    (
        "a released enabling key holds at once",
        release_enabling_holds,
    ),
    (
        "a payload is published, refused while floating or bad",
        payload_set_and_refused,
    ),
    (
        "a speed override is checked at the call, moot outside a track, pauses and resumes one",
        override_pauses_and_resumes,
    ),
];

/// Runs every check, each on a fresh rig from `make`.
pub fn run_all(make: &mut dyn FnMut() -> Box<dyn Rig>) -> Result<(), ConformanceError> {
    for (check, f) in CHECKS {
        let mut rig = make();
        f(rig.as_mut()).map_err(|detail| ConformanceError { check, detail })?;
    }
    Ok(())
}

/// Cycles the longest any check waits for the arm: bring-up on a bus takes a few hundred.
const MAX_CYCLES: usize = 2000;

fn settle(
    rig: &mut dyn Rig,
    what: &str,
    done: impl Fn(&ArmState) -> bool,
) -> Result<ArmState, String> {
    for _ in 0..MAX_CYCLES {
        let state = rig.arm().state();
        if done(&state) {
            return Ok(state);
        }
        rig.cycle();
    }
    let state = rig.arm().state();
    Err(format!(
        "{what}: not after {MAX_CYCLES} cycles; the arm is {}",
        state.phase
    ))
}

fn request(result: Result<RequestId, ArmError>, what: &str) -> Result<RequestId, String> {
    result.map_err(|e| format!("{what}: {e}"))
}

fn holding(rig: &mut dyn Rig) -> Result<(), String> {
    request(rig.arm().bring_up(), "bring-up")?;
    settle(rig, "bring-up", |s| s.phase == Phase::Disabled)?;
    home(rig)?;
    request(rig.arm().enable(), "enable")?;
    settle(rig, "enable", |s| s.phase == Phase::Holding)?;
    Ok(())
}

/// Homes a disabled arm until every joint is referenced.
fn home(rig: &mut dyn Rig) -> Result<(), String> {
    request(rig.arm().home(), "home")?;
    settle(rig, "homing", |s| {
        s.phase == Phase::Disabled && s.referenced.iter().all(|&r| r)
    })?;
    Ok(())
}

/// A trajectory of `points` setpoints from the arm's pose, moving q1 by `offset` first and
/// then 1 mrad a cycle.
fn trajectory(rig: &dyn Rig, offset: f64, points: usize) -> Result<Trajectory, String> {
    let q0 = rig.arm().state().position;
    let setpoints = (0..points)
        .map(|i| {
            let mut q = q0;
            q[0] += offset + 0.001 * i as f64;
            TrajectoryPoint {
                position: q,
                velocity: Joints::zeros(),
            }
        })
        .collect();
    Trajectory::new(rig.period(), setpoints).map_err(|e| e.to_string())
}

fn expect<T: PartialEq + std::fmt::Debug>(what: &str, got: T, want: T) -> Result<(), String> {
    if got == want {
        Ok(())
    } else {
        Err(format!("{what}: expected {want:?}, got {got:?}"))
    }
}

fn ids_increase(rig: &mut dyn Rig) -> Result<(), String> {
    let arm = rig.arm();
    let ids = [
        request(arm.bring_up(), "bring-up")?,
        request(arm.hold(), "hold")?,
        request(arm.quick_stop(), "quick stop")?,
        request(arm.fault_reset(), "fault reset")?,
    ];
    if ids.windows(2).all(|w| w[0] < w[1]) {
        Ok(())
    } else {
        Err(format!("ids not increasing: {ids:?}"))
    }
}

fn admitted_in_effect(rig: &mut dyn Rig) -> Result<(), String> {
    expect(
        "request in effect before any",
        rig.arm().state().request,
        None,
    )?;
    let up = request(rig.arm().bring_up(), "bring-up")?;
    let s = settle(rig, "bring-up", |s| s.phase == Phase::Disabled)?;
    expect("request in effect after bring-up", s.request, Some(up))?;
    home(rig)?;
    let enable = request(rig.arm().enable(), "enable")?;
    let s = settle(rig, "enable", |s| s.phase == Phase::Holding)?;
    expect("request in effect after enable", s.request, Some(enable))?;
    // A refused request leaves the one in effect as it was.
    let bring_up = request(rig.arm().bring_up(), "bring-up while holding")?;
    let s = settle(rig, "the bring-up refused", |s| {
        s.last_refusal.is_some_and(|r| r.request == bring_up)
    })?;
    expect("request in effect after a refusal", s.request, Some(enable))
}

fn refusal_names_request(rig: &mut dyn Rig) -> Result<(), String> {
    let id = request(rig.arm().enable(), "enable while offline")?;
    let s = settle(rig, "the enable refused", |s| s.last_refusal.is_some())?;
    let r = s.last_refusal.ok_or("no refusal")?;
    expect("refused request", r.request, id)?;
    expect("refused command", r.command, "enable")?;
    expect("why", r.why, "the arm is not brought up")?;
    expect("phase", s.phase, Phase::Offline)?;
    request(rig.arm().bring_up(), "bring-up")?;
    settle(rig, "bring-up", |s| s.phase == Phase::Disabled)?;
    let hold = request(rig.arm().hold(), "hold while disabled")?;
    let s = settle(rig, "the hold refused", |s| {
        s.last_refusal.is_some_and(|r| r.request == hold)
    })?;
    let r = s.last_refusal.ok_or("no refusal")?;
    expect("why", r.why, "the drives are not enabled")?;
    expect(
        "text",
        r.to_string(),
        "hold refused: the drives are not enabled".into(),
    )
}

fn progress_names_request(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    let t = trajectory(rig, 0.0, 20)?;
    let id = request(rig.arm().track(t), "track")?;
    let s = settle(rig, "the trajectory's end", |s| {
        s.phase == Phase::Holding && s.track.is_some_and(|p| p.request == id && p.done())
    })?;
    let p = s.track.ok_or("no progress")?;
    expect("progress length", p.len, 20)?;
    expect("request in effect", s.request, Some(id))?;
    // A second trajectory's progress names the second request, not the first.
    let t = trajectory(rig, 0.0, 5)?;
    let again = request(rig.arm().track(t), "second track")?;
    let s = settle(rig, "the second trajectory's end", |s| {
        s.phase == Phase::Holding && s.track.is_some_and(|p| p.request == again && p.done())
    })?;
    expect("second length", s.track.map(|p| p.len), Some(5))
}

fn far_start_refused(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    let t = trajectory(rig, 0.5, 3)?;
    let id = request(rig.arm().track(t), "track from afar")?;
    let s = settle(rig, "the track refused", |s| s.last_refusal.is_some())?;
    let r = s.last_refusal.ok_or("no refusal")?;
    expect("refused request", r.request, id)?;
    expect(
        "why",
        r.why,
        "the trajectory does not start at the current pose",
    )?;
    expect("phase", s.phase, Phase::Holding)?;
    expect("progress", s.track.map(|p| p.request), None)
}

const STOPPED: Phase = Phase::QuickStopped {
    reason: StopReason::Requested,
};

fn quick_stop_needs_reset(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    let stop = request(rig.arm().quick_stop(), "quick stop")?;
    let s = settle(rig, "the stop", |s| s.phase == STOPPED)?;
    expect("request in effect", s.request, Some(stop))?;
    let enable = request(rig.arm().enable(), "enable while stopped")?;
    let s = settle(rig, "the enable refused", |s| {
        s.last_refusal.is_some_and(|r| r.request == enable)
    })?;
    expect(
        "why",
        s.last_refusal.map(|r| r.why),
        Some("reset the quick stop first"),
    )?;
    let reset = request(rig.arm().fault_reset(), "fault reset")?;
    let s = settle(rig, "the reset", |s| s.phase == Phase::Disabled)?;
    expect("request in effect", s.request, Some(reset))
}

fn stop_before_bring_up(rig: &mut dyn Rig) -> Result<(), String> {
    request(rig.arm().quick_stop(), "quick stop while offline")?;
    settle(rig, "the stop", |s| s.phase == STOPPED)?;
    request(rig.arm().fault_reset(), "fault reset")?;
    settle(rig, "back offline", |s| s.phase == Phase::Offline)?;
    Ok(())
}

fn teach_params_at_call(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    let before = rig.arm().state().request;
    let bad = TeachParams {
        friction_compensation: 1.5,
        ..TeachParams::default()
    };
    match rig.arm().teach(bad) {
        Err(ArmError::TeachParams {
            field: "friction_compensation",
            ..
        }) => {}
        other => return Err(format!("expected a TeachParams error, got {other:?}")),
    }
    rig.cycle();
    rig.cycle();
    let s = rig.arm().state();
    expect("phase", s.phase, Phase::Holding)?;
    expect("request in effect", s.request, before)
}

fn moot_is_not_refused(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    request(rig.arm().enable(), "enable while holding")?;
    request(rig.arm().refresh_enabling(), "refresh outside teach")?;
    request(rig.arm().release_enabling(), "release outside teach")?;
    request(rig.arm().fault_reset(), "reset with nothing to reset")?;
    for _ in 0..3 {
        rig.cycle();
    }
    let s = rig.arm().state();
    expect("phase", s.phase, Phase::Holding)?;
    expect("refusal", s.last_refusal, None)
}

fn referenced_before_enable(rig: &mut dyn Rig) -> Result<(), String> {
    request(rig.arm().bring_up(), "bring-up")?;
    let s = settle(rig, "bring-up", |s| s.phase == Phase::Disabled)?;
    let unreferenced = JointSet::where_flag(&s.referenced, false);
    if unreferenced.is_empty() {
        // Absolute encoders only: homing changes nothing and enable is admitted.
        home(rig)?;
        let id = request(rig.arm().enable(), "enable")?;
        let s = settle(rig, "enable", |s| s.phase == Phase::Holding)?;
        return expect("request in effect", s.request, Some(id));
    }
    let id = request(rig.arm().enable(), "enable")?;
    let s = settle(rig, "the enable's refusal", |s| {
        s.last_refusal.is_some_and(|r| r.request == id)
    })?;
    expect("phase", s.phase, Phase::Disabled)?;
    let refusal = s.last_refusal.ok_or("no refusal")?;
    expect("refused joints", refusal.joints, unreferenced)?;
    expect(
        "refusal",
        refusal.to_string(),
        format!("enable refused: {unreferenced} not referenced: home them first"),
    )?;
    home(rig)?;
    let id = request(rig.arm().enable(), "enable after homing")?;
    let s = settle(rig, "enable after homing", |s| s.phase == Phase::Holding)?;
    expect("request in effect", s.request, Some(id))
}

fn release_enabling_holds(rig: &mut dyn Rig) -> Result<(), String> {
    holding(rig)?;
    // A timeout no test outlasts: only the release can end the float.
    let params = TeachParams {
        enabling_timeout: Duration::from_secs(3600),
        ..TeachParams::default()
    };
    let teach = request(rig.arm().teach(params), "teach")?;
    request(rig.arm().refresh_enabling(), "refresh")?;
    settle(rig, "float", |s| {
        s.phase == Phase::Teaching { floating: true }
    })?;
    request(rig.arm().release_enabling(), "release")?;
    // Taken at the next cycle, published by the one after at the latest.
    rig.cycle();
    rig.cycle();
    let s = rig.arm().state();
    expect("phase", s.phase, Phase::Teaching { floating: false })?;
    expect("request in effect", s.request, Some(teach))
}

fn payload_set_and_refused(rig: &mut dyn Rig) -> Result<(), String> {
    let described = rig.arm().state().payload;
    holding(rig)?;
    expect(
        "payload before any request",
        rig.arm().state().payload,
        described,
    )?;
    // Bad payloads never reach the loop.
    for (bad, field) in [
        (Payload::point(-1.0, Default::default()), "mass"),
        (Payload::point(f64::NAN, Default::default()), "mass"),
        (Payload::point(1.0, [0.0, f64::INFINITY, 0.0].into()), "com"),
        (Payload::point(1.0, [0.0, 0.0, 5.0].into()), "com"),
    ] {
        match rig.arm().set_payload(bad) {
            Err(ArmError::Payload { field: f, .. }) if f == field => {}
            other => return Err(format!("{bad:?}: expected a {field} error, got {other:?}")),
        }
    }
    // Holding: admitted, in effect, published.
    let tool = Payload::point(1.5, [0.0, 0.0, 0.05].into());
    let id = request(rig.arm().set_payload(tool), "set payload while holding")?;
    let s = settle(rig, "the payload", |s| s.payload == tool)?;
    expect("request in effect", s.request, Some(id))?;
    expect("phase", s.phase, Phase::Holding)?;
    // Floating: refused, the payload stays.
    let params = TeachParams {
        enabling_timeout: Duration::from_secs(3600),
        ..TeachParams::default()
    };
    request(rig.arm().teach(params), "teach")?;
    request(rig.arm().refresh_enabling(), "refresh")?;
    settle(rig, "float", |s| {
        s.phase == Phase::Teaching { floating: true }
    })?;
    let other = Payload::point(0.5, Default::default());
    let id = request(rig.arm().set_payload(other), "set payload while floating")?;
    let s = settle(rig, "the refusal", |s| {
        s.last_refusal.is_some_and(|r| r.request == id)
    })?;
    expect("payload while floating", s.payload, tool)?;
    expect(
        "refusal",
        s.last_refusal.map(|r| r.to_string()),
        Some(format!(
            "set payload refused: {}",
            crate::admission::PAYLOAD_WHILE_FLOATING
        )),
    )?;
    // The key let go: the arm holds in teach mode and takes it.
    request(rig.arm().release_enabling(), "release")?;
    settle(rig, "hold", |s| {
        s.phase == Phase::Teaching { floating: false }
    })?;
    let id = request(rig.arm().set_payload(other), "set payload, key released")?;
    let s = settle(rig, "the new payload", |s| s.payload == other)?;
    expect("request in effect", s.request, Some(id))?;
    expect("phase", s.phase, Phase::Teaching { floating: false })
}

fn override_pauses_and_resumes(rig: &mut dyn Rig) -> Result<(), String> {
    for bad in [1.5, -0.1, f64::NAN] {
        match rig.arm().set_override(bad) {
            Err(ArmError::Override { .. }) => {}
            other => {
                return Err(format!(
                    "override {bad}: expected an Override error, got {other:?}"
                ));
            }
        }
    }
    holding(rig)?;
    let before = rig.arm().state().request;
    request(rig.arm().set_override(0.5), "override while holding")?;
    for _ in 0..3 {
        rig.cycle();
    }
    let s = rig.arm().state();
    expect("phase after a moot override", s.phase, Phase::Holding)?;
    expect("refusal", s.last_refusal, None)?;
    expect("request in effect", s.request, before)?;
    let t = trajectory(rig, 0.0, 400)?;
    let id = request(rig.arm().track(t), "track")?;
    settle(rig, "tracking", |s| {
        s.phase == Phase::Tracking && s.track.is_some_and(|p| p.request == id && p.index >= 5)
    })?;
    request(rig.arm().set_override(0.0), "pause")?;
    // The controller ramps the rate down within a quarter second; the fake at once.
    settle(rig, "paused", |s| s.track.is_some_and(|p| p.rate == 0.0))?;
    let paused = rig.arm().state().track.ok_or("no progress")?;
    for _ in 0..50 {
        rig.cycle();
    }
    let s = rig.arm().state();
    expect("phase while paused", s.phase, Phase::Tracking)?;
    expect(
        "progress while paused",
        s.track.map(|p| p.index),
        Some(paused.index),
    )?;
    expect("request in effect while paused", s.request, Some(id))?;
    if paused.done() {
        return Err(format!("paused at the end already: {paused:?}"));
    }
    request(rig.arm().set_override(1.0), "resume")?;
    settle(rig, "the end after the resume", |s| {
        s.phase == Phase::Holding && s.track.is_some_and(|p| p.request == id && p.done())
    })?;
    Ok(())
}

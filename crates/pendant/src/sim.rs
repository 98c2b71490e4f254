//! What the pendant needs from a simulated arm beyond the `Arm` trait: a hand to push it with.
//! The embedded simulator implements [`SimControls`] with a thin adapter over its handle; a
//! real arm has none, and the jog keys then only log that.

/// A jog key's direction in the arm's base frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JogDirection {
    /// +x (forward on Manfred): the Right arrow.
    XPlus,
    /// -x: the Left arrow.
    XMinus,
    /// +y: Page Up.
    YPlus,
    /// -y: Page Down.
    YMinus,
    /// +z (up): the Up arrow.
    ZPlus,
    /// -z: the Down arrow.
    ZMinus,
}

impl JogDirection {
    /// The displacement of one press of `step` metres, base frame.
    pub fn delta(self, step: f64) -> [f64; 3] {
        match self {
            JogDirection::XPlus => [step, 0.0, 0.0],
            JogDirection::XMinus => [-step, 0.0, 0.0],
            JogDirection::YPlus => [0.0, step, 0.0],
            JogDirection::YMinus => [0.0, -step, 0.0],
            JogDirection::ZPlus => [0.0, 0.0, step],
            JogDirection::ZMinus => [0.0, 0.0, -step],
        }
    }
}

/// The simulator refused a jog (in the binary: its hand command could not reach the
/// simulator's thread). The pendant logs it as a warning and goes on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct JogError(
    /// The simulator's own message, shown after `jog: ` in the log.
    pub String,
);

/// The simulated hand: a spring-damper from the tool to a target the jog keys move. Calls
/// must not block (the adapter forwards them to the simulator's thread). The pendant grips
/// when teach mode starts, jogs only in teach mode and lets go when it ends.
pub trait SimControls: Send {
    /// Take hold of the tool where it is: the hand's target is the tool's position now, so
    /// the hand pulls nowhere until a jog moves it.
    fn grip(&mut self);
    /// Move the hand's target by `delta` (m, base frame), from where the hand holds (from
    /// the tool when it holds nothing).
    fn jog(&mut self, delta: [f64; 3]) -> Result<(), JogError>;
    /// Let go of the arm.
    fn release(&mut self);
}

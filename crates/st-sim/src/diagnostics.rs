//! What the simulator's fidelity checks read besides episodes: the source object's settle, step
//! by step ([`crate::Env::settle_trace`]), for comparison with PhysX's (`tools/physx/settle.py`,
//! the `settle_trace` example).

use crate::math::{Iso, V3};

/// One physics step of a [`SettleTrace`].
#[derive(Clone, Debug, PartialEq)]
pub struct SettleSample {
    /// The object's world pose after the step.
    pub pose: Iso,
    /// Its world angular velocity after the step (rad/s).
    pub angvel: V3,
}

/// The source object's settle after the unlock, step by step (see [`crate::Env::settle_trace`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SettleTrace {
    /// World pose at the unlock, where the untilted settle starts.
    pub unlock: Iso,
    /// One sample per 2 ms physics step from the unlock to the end of the settle.
    pub steps: Vec<SettleSample>,
}

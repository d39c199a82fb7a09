//! Where and when the ball is to be caught, and when refinement stops (paper V-B, V-D).
//!
//! The estimate carries a catch that needs no robot model: a flying or bouncing ball is caught
//! where its predicted path crosses the catch plane `x = catch_plane_x_m`, a plane across the
//! throw inside the arm's reach; a rolling ball where its path crosses the goal line
//! `x = goal_line_x_m` (V-D). Refinement stops once that catch time is within the gripper's
//! closing time. The paper's selection with the arm's kinematics (V-E) is [`crate::select`],
//! which needs the arm's current state.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use shared_types::flight::{AdvanceError, BallState, BallisticModel};

/// The catch geometry and timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CatchConfig {
    /// The plane `x = catch_plane_x_m` (m) in which a flying or bouncing ball is caught: in the
    /// middle of the interception region in front of the arm (x from 0.6 to 1.0 m). The
    /// estimator process replaces it with V-E's selection on the arm's joints
    /// ([`crate::select`]); this catch serves the offline command and the end of refinement.
    pub catch_plane_x_m: f64,
    /// The goal line `x = goal_line_x_m` (m) on the floor where a rolling ball is caught (V-D);
    /// default 1.2, the cell's (the arm's level catch pose near the floor needs it there).
    pub goal_line_x_m: f64,
    /// The gripper's closing time (s): refinement stops when the predicted catch is this close.
    pub gripper_closing_secs: f64,
    /// How far past `t₀` the path is searched for the catch (s).
    pub horizon_secs: f64,
    /// Step of that search (s); the crossing is then bisected to round-off.
    pub search_step_secs: f64,
}

impl Default for CatchConfig {
    fn default() -> Self {
        Self {
            catch_plane_x_m: 0.8,
            goal_line_x_m: 1.2,
            gripper_closing_secs: 0.1,
            horizon_secs: 3.0,
            search_step_secs: 0.01,
        }
    }
}

/// The predicted catch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatchPrediction {
    /// Catch time `t×`, seconds since `t₀`.
    pub time_secs: f64,
    /// Catch point `p×`, world frame (m).
    pub point_in_world: Point3<f64>,
    /// Ball velocity at `p×`, world frame (m/s).
    pub velocity_in_world: Vector3<f64>,
    /// Floor impacts predicted before the catch.
    pub bounces: u32,
}

/// The first crossing of the plane `x = plane_x_m` by the ball travelling towards −x after
/// `start` (integrated with eq. 12, 13), or `None` if it does not cross before `horizon_secs`
/// (s since `t₀`). The second value counts the bounces since `t₀` predicted before the crossing,
/// or before the horizon. `start` is the launch state at `t₀`, or any later state of the same
/// flight that is still on the far side of the plane.
pub fn flight_crossing(
    model: &BallisticModel,
    start: &BallState,
    plane_x_m: f64,
    config: &CatchConfig,
) -> Result<(Option<CatchPrediction>, u32), AdvanceError> {
    let step = config.search_step_secs.max(1e-4);
    let mut before = *start;
    if before.position.x <= plane_x_m {
        return Ok((None, before.bounces));
    }
    while before.time_secs < config.horizon_secs {
        let after = model.state_at(&before, (before.time_secs + step).min(config.horizon_secs))?;
        if after.position.x <= plane_x_m {
            // Bisect the crossing inside (before, after].
            let (mut low, mut high) = (before.time_secs, after.time_secs);
            let mut crossing = after;
            for _ in 0..60 {
                let mid = 0.5 * (low + high);
                if mid <= low || mid >= high {
                    break;
                }
                let state = model.state_at(&before, mid)?;
                if state.position.x <= plane_x_m {
                    high = mid;
                    crossing = state;
                } else {
                    low = mid;
                }
            }
            let prediction = CatchPrediction {
                time_secs: crossing.time_secs,
                point_in_world: crossing.position,
                velocity_in_world: crossing.velocity,
                bounces: crossing.bounces,
            };
            return Ok((Some(prediction), crossing.bounces));
        }
        if after.time_secs <= before.time_secs {
            break;
        }
        before = after;
    }
    Ok((None, before.bounces))
}

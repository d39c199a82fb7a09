//! Resolution of a camera twist into joint velocities, eq. 24 of the paper, and the gradient of
//! the joint-limit index for its null-space term.

use super::{AXES, JointVector, SmartSixOnTrack, TRACK_INDEX};
use nalgebra::{Matrix6, SMatrix, Vector6};

/// Tuning of the pseudo-inverse of eq. 24.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistResolution {
    /// Damping λ of `J# = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹`, which bounds joint speeds near singularities.
    pub damping: f64,
    /// Weight of track motion relative to joint motion (`W = diag(1, …, 1, w)`): above 1 the
    /// slow track moves less, as the paper's section VIII asks.
    pub track_weight: f64,
}

impl Default for TwistResolution {
    fn default() -> Self {
        Self {
            damping: 1e-3,
            track_weight: 4.0,
        }
    }
}

/// Why [`SmartSixOnTrack::joint_velocities_for_camera_twist`] gave no velocities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TwistResolutionError {
    /// The configuration, the twist or the secondary velocities hold a NaN or an infinity, or
    /// the damping or the track weight is not positive.
    #[error(
        "eq. 24: configuration, twist or secondary velocities not finite, \
         or damping / track weight not positive"
    )]
    InvalidInput,
}

impl SmartSixOnTrack {
    /// Joint velocities of eq. 24: `q̇ = J#(q)·v + (I − J#(q) J(q))·s`.
    ///
    /// `v = T_c·v_c^c` is the camera twist `[ṗ_c; ω_c]` in world coordinates (the controller
    /// rotates the camera-frame twist of eqs. 20–21 into the world with `R_c`), `s = K_r·q̇_r`
    /// the secondary joint velocities (joint-limit or singularity avoidance, less track motion),
    /// and `J#` the weighted damped pseudo-inverse of [`TwistResolution`]. The projector
    /// `I − J#J` keeps `s` from disturbing the camera (exactly so as λ → 0).
    pub fn joint_velocities_for_camera_twist(
        &self,
        q: &JointVector,
        camera_twist_in_world: &Vector6<f64>,
        secondary_q_dot: &JointVector,
        resolution: &TwistResolution,
    ) -> Result<JointVector, TwistResolutionError> {
        let finite = q.iter().all(|v| v.is_finite())
            && camera_twist_in_world.iter().all(|v| v.is_finite())
            && secondary_q_dot.iter().all(|v| v.is_finite())
            && resolution.damping.is_finite()
            && resolution.track_weight.is_finite();
        if !finite || resolution.damping <= 0.0 || resolution.track_weight <= 0.0 {
            return Err(TwistResolutionError::InvalidInput);
        }
        let jacobian = self.camera_jacobian(q);
        let mut inverse_weights = JointVector::repeat(1.0);
        inverse_weights[TRACK_INDEX] = 1.0 / resolution.track_weight;
        let mut weighted = jacobian;
        for (mut column, weight) in weighted.column_iter_mut().zip(inverse_weights.iter()) {
            column *= *weight;
        }
        let normal: Matrix6<f64> = weighted * jacobian.transpose()
            + Matrix6::identity() * resolution.damping * resolution.damping;
        // Positive definite for λ > 0 and finite entries, so the factorisation exists.
        let cholesky = normal
            .cholesky()
            .ok_or(TwistResolutionError::InvalidInput)?;
        // J# = W⁻¹Jᵀ(J W⁻¹ Jᵀ + λ²I)⁻¹, a 7×6 matrix.
        let pseudo_inverse: SMatrix<f64, AXES, 6> = weighted.transpose() * cholesky.inverse();
        let primary = pseudo_inverse * camera_twist_in_world;
        let null_space = secondary_q_dot - pseudo_inverse * (jacobian * secondary_q_dot);
        Ok(primary + null_space)
    }

    /// Gradient of [`SmartSixOnTrack::joint_limit_distance`]:
    /// `∂w_l/∂qᵢ = −(qᵢ − q̄ᵢ) / (n·(q_max,i − q_min,i)²)`; `q̇_r = k·∇w_l` in eq. 24 pushes
    /// every axis towards the middle of its range.
    pub fn joint_limit_distance_gradient(&self, q: &JointVector) -> JointVector {
        let (min, max) = (self.position_min(), self.position_max());
        JointVector::from_fn(|i, _| {
            let middle = 0.5 * (min[i] + max[i]);
            -(q[i] - middle) / (AXES as f64 * (max[i] - min[i]).powi(2))
        })
    }
}

//! The loop of the baseline policies ([`crate::baseline`]): per frame the policy's joint
//! velocities, through the controller's safety layer ([`geotask_uvs::limit_command`]), to the
//! arm; success judged on the ground truth as in [`super::drive`].

use super::trial::{LoopSetup, Verdict, trial_ending};
use super::*;
use crate::baseline::Policy;
use crate::device::{Arm, Camera, CameraFrame};

/// Runs `policy` on any arm and camera until success (held for the configured frames), the
/// step budget, or, once the policy has finished (a replay played to its end), for as many
/// frames as the success must hold with the arm at rest.
///
/// Every command sent is finite (a non-finite one is counted and replaced by zero), within
/// the speed limits and keeps every joint inside its limits over the period, by the same
/// safety layer as the UVS controller's.
pub(super) fn drive_policy<A: Arm, C: Camera>(
    arm: &mut A,
    camera: &mut C,
    setup: &LoopSetup<'_>,
    policy: &mut dyn Policy,
    observe: &mut impl FnMut(&StepView<'_>) -> Result<()>,
) -> Result<TrialResult> {
    let LoopSetup {
        config,
        trial,
        specs,
        size,
        uvs,
        judge,
        ..
    } = *setup;
    let limits = arm.limits()?;
    let dt = uvs.dt_secs;
    let n = arm.joint_positions_rad().len();
    let within = |q: &[f64]| {
        q.iter()
            .enumerate()
            .all(|(j, &x)| limits.position(j).is_none_or(|[l, h]| l <= x && x <= h))
    };
    let speed_ok = |qd: &[f64]| {
        qd.iter()
            .enumerate()
            .all(|(j, v)| v.abs() <= limits.speed(j) * (1.0 + 1e-9))
    };
    let (mut steps, mut held, mut rested) = (0usize, 0usize, 0usize);
    let mut success = false;
    let (mut max_speed, mut clamped) = (0.0f64, false);
    let (mut speed_violations, mut limit_violations, mut non_finite_commands) = (0, 0, 0);
    let mut last_truth = None;
    let mut start_position_error = None;
    let mut last_stamp: Option<u64> = None;
    // Every joint's largest distance from its start (a policy moves them all).
    let start_q = arm.joint_positions_rad().to_vec();
    let mut max_excursion: f64 = 0.0;
    for step in 0..config.max_steps {
        let CameraFrame {
            image,
            truth,
            stamp_nanos,
        } = camera.next_frame(arm.joint_positions_rad())?;
        // A frame no newer than the last one is not judged (a stalled camera).
        let fresh = last_stamp.is_none_or(|t| stamp_nanos > t);
        last_stamp = Some(stamp_nanos);
        let truth = truth.filter(|_| fresh);
        if start_position_error.is_none() {
            start_position_error = truth.as_ref().map(|t| t.position_error_m);
        }
        let Verdict {
            image_error_px,
            solved,
            ..
        } = judge.verdict(specs, truth.as_ref(), size)?;
        if let Some(t) = &truth {
            held = if solved { held + 1 } else { 0 };
            if held >= config.success_hold_frames {
                success = true;
                last_truth = Some((t.clone(), image_error_px));
                break;
            }
        }
        let q = arm.joint_positions_rad().to_vec();
        let commanded = match policy.command(&image, &q, dt)? {
            Some(v) if v.len() == n => v,
            Some(v) => {
                return Err(Error::InvalidParam {
                    field: "policy",
                    reason: format!("{} joint velocities for an arm of {n}", v.len()),
                });
            }
            None => {
                rested += 1;
                vec![0.0; n]
            }
        };
        let mut events = Vec::new();
        let q_dot = if commanded.iter().all(|v| v.is_finite()) {
            geotask_uvs::limit_command(&limits, dt, &q, &commanded, &mut events)
        } else {
            non_finite_commands += 1;
            vec![0.0; n]
        };
        speed_violations += usize::from(!speed_ok(&q_dot));
        clamped |= arm.send_joint_velocities(&q_dot)?;
        max_speed = q_dot.iter().fold(max_speed, |m, v| m.max(v.abs()));
        limit_violations += usize::from(!within(arm.joint_positions_rad()));
        max_excursion = arm
            .joint_positions_rad()
            .iter()
            .zip(&start_q)
            .map(|(q, q0)| (q - q0).abs())
            .fold(max_excursion, f64::max);
        let record = StepRecord {
            image_error_px: image_error_px.clone().unwrap_or_default(),
            telemetry: Telemetry {
                step,
                mode: Mode::Servoing,
                value: Vec::new(),
                value_norm: None,
                commanded_rad_per_sec: commanded,
                applied_rad_per_sec: q_dot,
                condition_number: None,
                events,
            },
            q_rad: arm.joint_positions_rad().to_vec(),
        };
        observe(&StepView {
            trial,
            frame: &image,
            truth: truth.as_ref(),
            points_px: None,
            annotations: &Annotations::default(),
            record: &record,
        })?;
        steps = step + 1;
        if let Some(t) = truth {
            last_truth = Some((t, image_error_px));
        }
        if rested > config.success_hold_frames {
            break;
        }
    }
    arm.send_joint_velocities(&vec![0.0; n])?;
    let (final_px, pos, ang, ended_farther) =
        trial_ending(last_truth.as_ref(), success, start_position_error);
    Ok(TrialResult {
        success,
        steps,
        final_image_error_px: final_px,
        final_position_error_m: pos,
        final_angle_error_rad: ang,
        max_joint_speed: max_speed,
        reestimations: 0,
        arm_clamped: clamped,
        limit_violated: limit_violations > 0,
        final_mode: Mode::Servoing,
        // A policy needs no features: every step had what it acts on.
        features_share: 1.0,
        correct_share: 0.0,
        speed_violations,
        limit_violations,
        non_finite_commands,
        ended_farther,
        // A policy has no stop of its own but coming to rest (its replay finished, or it
        // predicts no motion): a failure ending farther without it drove away.
        runaway: ended_farther && rested <= config.success_hold_frames,
        max_excursion_rad: max_excursion,
    })
}

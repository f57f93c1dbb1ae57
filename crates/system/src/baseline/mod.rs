//! The baselines of thesis 7.3 as closed-loop policies (docs/UVS.md, "Baselines"): trajectory
//! replay ([`replay`]) and behaviour cloning ([`bc`]). Unlike the feature providers they do
//! not feed the UVS controller: a [`Policy`] maps the frame and the joint positions straight
//! to joint velocities, which pass the controller's own safety layer
//! ([`geotask_uvs::limit_command`]) before the arm, and success is judged on the simulator's
//! ground truth exactly as for the providers. The thesis's third baseline, SAC with a reward
//! classifier, is not built: the thesis's own attempt did not train (its Fig. A.8).

pub mod bc;
pub mod replay;
#[cfg(test)]
mod tests;

use crate::error::{Error, Result};
use crate::provider::ProviderKind;
use crate::servo::ServoConfig;
use geotask_sim::raster::RgbFrame;

/// A policy: joint velocities from what the arm and the camera give.
pub trait Policy {
    /// The joint velocities (rad/s, every joint) to hold for the next period of `dt_secs`,
    /// from the camera frame and the measured joint positions; `None` once the policy has
    /// nothing more to do (a replay played to its end: the arm rests).
    ///
    /// # Errors
    /// When the policy cannot act on the frame (a network that fails).
    fn command(
        &mut self,
        frame: &RgbFrame,
        q_rad: &[f64],
        dt_secs: f64,
    ) -> Result<Option<Vec<f64>>>;
}

/// What a policy provider loads once per run (and per worker thread).
pub enum PolicyData {
    /// The recorded trajectory and how it is played.
    Replay(replay::Recording, replay::ReplayMode),
    /// The trained regressor (boxed: the network is large beside a recording).
    Bc(Box<bc::BcRun>),
}

impl PolicyData {
    /// Loads what `config`'s provider needs: the demo of `replay`, the run of `bc`; `None`
    /// for the other providers.
    ///
    /// # Errors
    /// A demo or run that cannot be read; a demo of another task than the config's.
    pub fn load(config: &ServoConfig) -> Result<Option<Self>> {
        Ok(match config.provider {
            ProviderKind::Replay => {
                let path = config.demo.as_ref().ok_or(Error::InvalidParam {
                    field: "demo",
                    reason: "the replay provider needs a kinesthetic demo (--data)".into(),
                })?;
                let recording = replay::Recording::load(path)?;
                if let Some(task) = recording.task
                    && task != config.task
                {
                    return Err(Error::InvalidParam {
                        field: "demo",
                        reason: format!(
                            "{} shows task {task}, the trials are {}",
                            path.display(),
                            config.task
                        ),
                    });
                }
                Some(Self::Replay(recording, config.replay))
            }
            ProviderKind::Bc => {
                let path = config.models.first().ok_or(Error::InvalidParam {
                    field: "models",
                    reason: "the bc provider needs a trained run (--model RUN)".into(),
                })?;
                Some(Self::Bc(Box::new(bc::BcRun::load(path)?)))
            }
            _ => None,
        })
    }

    /// The taught start of a replay's recording (for [`crate::servo::StartProtocol::Taught`]).
    pub fn taught_start(&self) -> Result<replay::TaughtStart> {
        match self {
            Self::Replay(recording, _) => recording.taught_start(),
            Self::Bc(_) => Err(Error::InvalidParam {
                field: "start",
                reason: "the taught start is a replay's (its recording's first pose)".into(),
            }),
        }
    }

    /// The policy of one trial starting at `q_start_rad`.
    pub fn policy(&self, q_start_rad: &[f64]) -> Result<Box<dyn Policy + '_>> {
        Ok(match self {
            Self::Replay(recording, mode) => {
                Box::new(replay::ReplayPolicy::new(recording, *mode, q_start_rad)?)
            }
            Self::Bc(run) => Box::new(bc::BcPolicy::new(run)),
        })
    }
}

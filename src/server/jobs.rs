//! The environment work of a request (make, reset, reset_ended, step, set_settings): runs on
//! the rayon pool, never on the I/O task, and returns the session with the encoded reply.

use super::backend::StepBuffers;
use super::backend::{BackendError, BackendErrorKind, BackendFactory, EnvBackend, Spaces};
use super::protocol::{
    self, BoxSpace, DType, ErrorCode, Infos, NdArray, ProtocolError, ResetReply, Settings,
    SpacesReply, StepReply,
};

/// One client's vector env and its reusable buffers.
pub(crate) struct Session {
    pub(crate) env: Box<dyn EnvBackend>,
    pub(crate) spaces: Spaces,
    pub(crate) num_envs: usize,
    actions: Vec<f32>,
    obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

/// The work of one request.
pub(crate) enum Job {
    Make {
        env_id: String,
        num_envs: usize,
        settings: Vec<Settings>,
    },
    Reset {
        seed: Option<u64>,
        options: Option<Vec<Settings>>,
    },
    Step {
        actions: NdArray,
    },
    ResetEnded,
    SetSettings {
        env_index: usize,
        settings: Settings,
    },
}

/// What a job leaves: the session to keep (None: no env), whether it is reset, the reply.
pub(crate) struct Outcome {
    pub(crate) session: Option<Session>,
    pub(crate) reset_done: bool,
    pub(crate) reply: Vec<u8>,
}

impl Outcome {
    fn error(session: Option<Session>, reset_done: bool, rid: u64, e: &ProtocolError) -> Self {
        Self {
            session,
            reset_done,
            reply: protocol::encode_error(rid, e),
        }
    }
}

/// `settings` as `n` maps: none (defaults), one (for every env) or exactly `n`; `name` is
/// the request field, for the error.
pub(crate) fn expand_settings(
    name: &str,
    settings: Vec<Settings>,
    n: usize,
) -> Result<Vec<Settings>, ProtocolError> {
    match settings.len() {
        0 => Ok(vec![Settings::default(); n]),
        1 => Ok(vec![settings.into_iter().next().unwrap_or_default(); n]),
        len if len == n => Ok(settings),
        len => Err(ProtocolError::new(
            ErrorCode::InvalidArgument,
            format!("{name} has {len} maps; give 0, 1 or num_envs = {n}"),
        )),
    }
}

fn box_space(low: &[f32], high: &[f32]) -> BoxSpace {
    let shape = vec![low.len() as u64];
    BoxSpace {
        dtype: DType::Float32,
        shape: shape.clone(),
        low: NdArray::from_f32(shape.clone(), low),
        high: NdArray::from_f32(shape, high),
    }
}

/// The body of `spaces` and `make` replies.
pub(crate) fn spaces_reply(spaces: &Spaces, num_envs: usize) -> SpacesReply {
    SpacesReply {
        num_envs: num_envs as u64,
        observation: box_space(&spaces.obs_low, &spaces.obs_high),
        action: box_space(&spaces.action_low, &spaces.action_high),
    }
}

fn backend_error(e: BackendError) -> ProtocolError {
    let code = match e.kind {
        BackendErrorKind::InvalidArgument => ErrorCode::InvalidArgument,
        BackendErrorKind::BadSettings => ErrorCode::BadSettings,
        BackendErrorKind::Env => ErrorCode::EnvError,
    };
    ProtocolError::new(code, e.message)
}

/// Checks the backend's infos against PROTOCOL.md (every entry an array over the `n` envs
/// with a bool mask `_name` of shape `[n]`) and zeroes the rows the mask leaves out, so that
/// a client never sees a backend's placeholder (NaN, stale values) there.
pub(crate) fn normalize_infos(infos: &mut Infos, n: usize) -> Result<(), ProtocolError> {
    let bad = |name: &str, why: &str| {
        ProtocolError::new(
            ErrorCode::EnvError,
            format!("environment returned info {name:?} {why}"),
        )
    };
    let n64 = n as u64;
    for (name, array) in infos.iter() {
        if array.check_len(name).is_err() || array.shape.first() != Some(&n64) {
            return Err(bad(name, "not shaped [num_envs, ...]"));
        }
        let mask_name = match name.strip_prefix('_') {
            Some(of) if infos.contains_key(of) => continue,
            Some(_) => return Err(bad(name, "is a mask without its entry")),
            None => format!("_{name}"),
        };
        let ok = infos
            .get(&mask_name)
            .is_some_and(|m| m.shape == [n64] && m.to_bool().is_ok());
        if !ok {
            return Err(bad(name, "has no bool mask `_name` of shape [num_envs]"));
        }
    }
    let masks: Vec<(String, Vec<bool>)> = infos
        .iter()
        .filter(|(name, _)| !name.starts_with('_'))
        .filter_map(|(name, _)| {
            let m = infos.get(&format!("_{name}"))?.to_bool().ok()?;
            Some((name.clone(), m))
        })
        .collect();
    for (name, mask) in masks {
        if let Some(array) = infos.get_mut(&name) {
            let row = array.data.len() / n.max(1);
            for (i, keep) in mask.iter().enumerate() {
                if !keep {
                    array.data[i * row..(i + 1) * row].fill(0);
                }
            }
        }
    }
    Ok(())
}

/// The reply of a `reset` or `reset_ended` job: the session's observations and the infos,
/// or the backend's error.
fn obs_reply(s: Session, kind: &str, rid: u64, result: Result<Infos, BackendError>) -> Outcome {
    let result = result.map_err(backend_error).and_then(|mut infos| {
        normalize_infos(&mut infos, s.num_envs)?;
        Ok(infos)
    });
    match result {
        Ok(infos) => {
            let reply = ResetReply {
                obs: NdArray::from_f32(vec![s.num_envs as u64, s.spaces.obs_dim() as u64], &s.obs),
                infos,
            };
            let reply = protocol::encode(kind, rid, &reply);
            Outcome {
                session: Some(s),
                reset_done: true,
                reply,
            }
        }
        Err(e) => Outcome::error(Some(s), false, rid, &e),
    }
}

fn make(
    backend: &dyn BackendFactory,
    env_id: &str,
    num_envs: usize,
    settings: &[Settings],
) -> Result<Session, ProtocolError> {
    let env = backend
        .make(env_id, num_envs, settings)
        .map_err(backend_error)?;
    let spaces = env.spaces();
    if env.num_envs() != num_envs
        || spaces.obs_low.len() != spaces.obs_high.len()
        || spaces.action_low.len() != spaces.action_high.len()
        || spaces.action_dim() == 0
    {
        return Err(ProtocolError::new(
            ErrorCode::EnvError,
            "environment reported inconsistent spaces or num_envs",
        ));
    }
    Ok(Session {
        num_envs,
        actions: Vec::with_capacity(num_envs * spaces.action_dim()),
        obs: vec![0.0; num_envs * spaces.obs_dim()],
        reward: vec![0.0; num_envs],
        terminated: vec![false; num_envs],
        truncated: vec![false; num_envs],
        spaces,
        env,
    })
}

fn step(mut s: Session, actions: &NdArray, reset_done: bool, rid: u64) -> Outcome {
    let shape = [s.num_envs as u64, s.spaces.action_dim() as u64];
    if let Err(e) = actions.read_f32_into("actions", &shape, &mut s.actions) {
        return Outcome::error(Some(s), reset_done, rid, &e);
    }
    let Session {
        env,
        actions,
        obs,
        reward,
        terminated,
        truncated,
        ..
    } = &mut s;
    let buffers = StepBuffers {
        obs,
        reward,
        terminated,
        truncated,
    };
    let result = env
        .step(actions, buffers)
        .map_err(backend_error)
        .and_then(|mut infos| {
            normalize_infos(&mut infos, s.num_envs)?;
            Ok(infos)
        });
    match result {
        Ok(infos) => {
            let n = s.num_envs as u64;
            let reply = StepReply {
                obs: NdArray::from_f32(vec![n, s.spaces.obs_dim() as u64], &s.obs),
                reward: NdArray::from_f32(vec![n], &s.reward),
                terminated: NdArray::from_bool(vec![n], &s.terminated),
                truncated: NdArray::from_bool(vec![n], &s.truncated),
                infos,
            };
            let reply = protocol::encode("step", rid, &reply);
            Outcome {
                session: Some(s),
                reset_done: true,
                reply,
            }
        }
        // The env's state is unknown after a failed step: ask for a reset.
        Err(e) => Outcome::error(Some(s), false, rid, &e),
    }
}

/// Runs `job` (on a rayon worker). The event loop only starts a job whose session checks
/// passed, so `session` is present for every job but `Make`.
pub(crate) fn run(
    backend: &dyn BackendFactory,
    session: Option<Session>,
    job: Job,
    reset_done: bool,
    rid: u64,
) -> Outcome {
    let no_env = || {
        let e = ProtocolError::new(ErrorCode::OutOfOrder, "no environment: send make first");
        Outcome::error(None, false, rid, &e)
    };
    match job {
        Job::Make {
            env_id,
            num_envs,
            settings,
        } => {
            drop(session);
            match make(backend, &env_id, num_envs, &settings) {
                Ok(s) => {
                    let reply = protocol::encode("make", rid, &spaces_reply(&s.spaces, num_envs));
                    Outcome {
                        session: Some(s),
                        reset_done: false,
                        reply,
                    }
                }
                Err(e) => Outcome::error(None, false, rid, &e),
            }
        }
        Job::Reset { seed, options } => {
            let Some(mut s) = session else {
                return no_env();
            };
            let result = s.env.reset(seed, options.as_deref(), &mut s.obs);
            obs_reply(s, "reset", rid, result)
        }
        Job::ResetEnded => {
            let Some(mut s) = session else {
                return no_env();
            };
            // `s.obs` holds the last step's (or reset's) observations: the rows of the envs
            // still running stay as they were.
            let result = s.env.reset_ended(&mut s.obs);
            obs_reply(s, "reset_ended", rid, result)
        }
        Job::Step { actions } => match session {
            Some(s) => step(s, &actions, reset_done, rid),
            None => no_env(),
        },
        Job::SetSettings {
            env_index,
            settings,
        } => {
            let Some(mut s) = session else {
                return no_env();
            };
            // A refusal leaves the env's settings (and its running episode) as they were.
            let reply = match s.env.set_settings(env_index, &settings) {
                Ok(()) => protocol::encode("set_settings", rid, &protocol::Empty {}),
                Err(e) => protocol::encode_error(rid, &backend_error(e)),
            };
            Outcome {
                session: Some(s),
                reset_done,
                reply,
            }
        }
    }
}

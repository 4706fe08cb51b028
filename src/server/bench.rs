//! Server throughput and latency against the in-process backend, in the same run: the
//! measuring code of `ridegym bench` and of `cargo bench -p ridegym-benchmarks --bench server`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::client::RemoteClient;
use super::protocol::{
    HelloRequest, MakeRequest, NdArray, Reply, Request, ResetRequest, Settings, StepRequest,
};
use super::{BackendFactory, Limits, ServeOptions, StepBuffers, spawn};

/// One vector size's throughput.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    /// Sub-environments.
    pub num_envs: usize,
    /// Env steps per second calling the backend directly.
    pub in_process_steps_per_s: f64,
    /// Env steps per second through the server over loopback TCP.
    pub remote_steps_per_s: f64,
}

/// Result of [`bench_loopback`].
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Throughput per vector size.
    pub rows: Vec<BenchRow>,
    /// Median round trip of `ping`, microseconds.
    pub ping_rtt_us: f64,
    /// Median round trip of a `step` of 1 env, microseconds.
    pub step_rtt_us: f64,
    /// Median in-process `step` of 1 env (the physics), microseconds.
    pub step_in_process_us: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Measures `env_id` of `factory` with `settings` (for every env) at each of `sizes`, each
/// for about `duration` in-process and as long through a server spawned on a free loopback
/// port; then the N = 1 round trips.
pub fn bench_loopback(
    factory: Arc<dyn BackendFactory>,
    env_id: &str,
    settings: &Settings,
    sizes: &[usize],
    duration: Duration,
) -> Result<BenchReport, String> {
    let mut opts = ServeOptions::new(factory.clone());
    opts.bind = "tcp://127.0.0.1:0".into();
    opts.limits = Limits {
        max_envs_per_client: sizes.iter().copied().max().unwrap_or(1).max(1),
        ..Limits::default()
    };
    let server = spawn(opts).map_err(|e| e.to_string())?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    let mut step_in_process = Vec::new();
    for &n in sizes {
        let mut env = factory
            .make(env_id, n, &vec![settings.clone(); n])
            .map_err(|e| e.to_string())?;
        let spaces = env.spaces();
        let actions = vec![0.25f32; n * spaces.action_dim()];
        let mut obs = vec![0.0f32; n * spaces.obs_dim()];
        let (mut r, mut te, mut tr) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
        env.reset(Some(1), None, &mut obs)
            .map_err(|e| e.to_string())?;
        let step = Request::Step(StepRequest {
            actions: NdArray::from_f32(vec![n as u64, spaces.action_dim() as u64], &actions),
        });
        let mut client = runtime.block_on(async {
            let mut c = RemoteClient::connect(server.endpoint(), Duration::from_secs(30)).await?;
            c.request(&Request::Hello(HelloRequest::default())).await?;
            let made = c
                .request(&Request::Make(MakeRequest {
                    env_id: env_id.into(),
                    num_envs: n as u64,
                    settings: vec![settings.clone()],
                }))
                .await?;
            if !matches!(made, Reply::Make(_)) {
                return Err(format!("make failed: {made:?}"));
            }
            c.request(&Request::Reset(ResetRequest {
                seed: Some(1),
                options: None,
            }))
            .await?;
            Ok::<_, String>(c)
        })?;
        // Alternate short rounds of both, so that drifting load on a shared machine hits
        // both sides alike.
        let rounds = 8u32;
        let slice = duration / rounds;
        let (mut local_steps, mut local_s) = (0usize, 0.0f64);
        let (mut remote_steps, mut remote_s) = (0usize, 0.0f64);
        for _ in 0..rounds {
            let t0 = Instant::now();
            while t0.elapsed() < slice {
                let t = Instant::now();
                env.step(
                    &actions,
                    StepBuffers {
                        obs: &mut obs,
                        reward: &mut r,
                        terminated: &mut te,
                        truncated: &mut tr,
                    },
                )
                .map_err(|e| e.to_string())?;
                if n == 1 {
                    step_in_process.push(t.elapsed().as_secs_f64() * 1e6);
                }
                local_steps += n;
            }
            local_s += t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            runtime.block_on(async {
                while t0.elapsed() < slice {
                    match client.request(&step).await? {
                        Reply::Step(_) => remote_steps += n,
                        other => return Err(format!("step failed: {other:?}")),
                    }
                }
                Ok::<(), String>(())
            })?;
            remote_s += t0.elapsed().as_secs_f64();
        }
        let in_process = local_steps as f64 / local_s;
        let remote = remote_steps as f64 / remote_s;
        drop(env);
        rows.push(BenchRow {
            num_envs: n,
            in_process_steps_per_s: in_process,
            remote_steps_per_s: remote,
        });
    }
    let action_dim = factory
        .make(env_id, 1, std::slice::from_ref(settings))
        .map_err(|e| e.to_string())?
        .spaces()
        .action_dim();
    let (ping, step_rtt) = runtime.block_on(async {
        let mut c = RemoteClient::connect(server.endpoint(), Duration::from_secs(30)).await?;
        c.request(&Request::Hello(HelloRequest::default())).await?;
        c.request(&Request::Make(MakeRequest {
            env_id: env_id.into(),
            num_envs: 1,
            settings: vec![settings.clone()],
        }))
        .await?;
        c.request(&Request::Reset(ResetRequest::default())).await?;
        let step = Request::Step(StepRequest {
            actions: NdArray::from_f32(vec![1, action_dim as u64], &vec![0.25; action_dim]),
        });
        let (mut ping, mut step_rtt) = (Vec::new(), Vec::new());
        for _ in 0..2000 {
            let t = Instant::now();
            c.request(&Request::Ping).await?;
            ping.push(t.elapsed().as_secs_f64() * 1e6);
            let t = Instant::now();
            c.request(&step).await?;
            step_rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
        Ok::<_, String>((median(ping), median(step_rtt)))
    })?;
    server.shutdown();
    Ok(BenchReport {
        rows,
        ping_rtt_us: ping,
        step_rtt_us: step_rtt,
        step_in_process_us: median(step_in_process),
    })
}

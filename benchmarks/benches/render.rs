//! Render cost per frame, beside the env step it accompanies: filling the scene from a v1 env
//! on its first bump, drawing the 640 x 384 frame, encoding it as a GIF frame, and one control
//! step (0.1 s = 100 physics steps) for the ratio.

use criterion::{Criterion, criterion_group, criterion_main};
use ridegym_core::env::{Env, EnvVersion, EpisodeSettings};
use ridegym_render::video::GifWriter;
use ridegym_render::{DEFAULT_HEIGHT, DEFAULT_WIDTH, Scene, draw_frame};
use std::hint::black_box;

/// A v1 env with its scene history on, stepped until its front axle is on the first bump.
fn env_on_first_bump() -> Env {
    let mut env = Env::new(EpisodeSettings::defaults_for(EnvVersion::V1), 0).unwrap();
    env.record_scene_history(Some(5.0)).unwrap();
    let first = env.road_layout().bump_starts_m[0];
    while env.simulation().outputs().front_axle_x < first {
        env.step(0.0).unwrap();
    }
    env
}

fn render(c: &mut Criterion) {
    let (w, h) = (DEFAULT_WIDTH, DEFAULT_HEIGHT);
    let env = env_on_first_bump();
    let mut scene = Scene::default();
    env.scene(&mut scene);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    let mut g = c.benchmark_group("render");
    g.bench_function("fill_scene", |b| {
        b.iter(|| {
            env.scene(&mut scene);
            black_box(&scene);
        })
    });
    g.bench_function("draw_frame_640x384", |b| {
        b.iter(|| {
            draw_frame(black_box(&scene), &mut rgb, w, h).unwrap();
        })
    });
    g.sample_size(20);
    let mut gif = GifWriter::new(std::io::sink(), w, h, 10.0).unwrap();
    g.bench_function("gif_frame_640x384", |b| {
        b.iter(|| gif.push(black_box(&rgb)).unwrap())
    });
    let mut stepping = env_on_first_bump();
    g.bench_function("env_step_v1_0.1s", |b| {
        b.iter(|| {
            if stepping.is_ended() {
                stepping.reset(None, None).unwrap();
            }
            stepping.step(black_box(0.0)).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);

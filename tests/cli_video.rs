//! `ridegym simulate --video` writes an animated GIF that decodes back to the frames it
//! announced, of the documented size, moving; an .mp4 without ffmpeg falls back to a GIF.

use std::path::Path;
use std::process::Command;

fn simulate_video(path: &Path, fps: &str) -> (String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_ridegym"))
        .args(["simulate", "--set", "n_bumps=1", "--time-limit-s", "3"])
        .args(["--video-fps", fps, "--video"])
        .arg(path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{stderr}");
    (String::from_utf8_lossy(&out.stdout).to_string(), stderr)
}

/// Every frame of a GIF as RGBA, with its delay (1/100 s).
fn decode(path: &Path) -> (u16, u16, Vec<(u16, Vec<u8>)>) {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut d = options
        .read_info(std::fs::File::open(path).unwrap())
        .expect("a GIF header");
    let (w, h) = (d.width(), d.height());
    let mut frames = Vec::new();
    while let Some(f) = d.read_next_frame().expect("a valid frame") {
        assert_eq!((f.width, f.height), (w, h), "full frames");
        frames.push((f.delay, f.buffer.to_vec()));
    }
    (w, h, frames)
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ridegym-video-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn simulate_video_writes_a_gif_that_decodes_to_the_announced_moving_frames() {
    let dir = temp_dir("gif");
    let path = dir.join("run.gif");
    let (_stdout, stderr) = simulate_video(&path, "10");
    let (w, h, frames) = decode(&path);
    assert_eq!((w, h), (640, 384));
    // One frame per 0.1 s of the episode (3 s at most; it may end earlier past the bump).
    assert!(
        stderr.contains(&format!("video: {} frames", frames.len())),
        "{stderr}"
    );
    assert!((10..=30).contains(&frames.len()), "{}", frames.len());
    assert!(frames.iter().all(|(delay, _)| *delay == 10));
    // The scene moves: consecutive frames differ (the road scrolls, the clock runs).
    for pair in frames.windows(2) {
        assert_ne!(pair[0].1, pair[1].1);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn simulate_video_mp4_without_ffmpeg_says_so_and_writes_a_gif() {
    let has_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    let dir = temp_dir("mp4");
    let path = dir.join("run.mp4");
    let (_stdout, stderr) = simulate_video(&path, "5");
    if has_ffmpeg {
        let bytes = std::fs::read(&path).expect("the mp4");
        // An MP4 starts with its `ftyp` box.
        assert_eq!(&bytes[4..8], b"ftyp");
    } else {
        assert!(
            stderr.contains("no mp4 encoder (ffmpeg) on PATH"),
            "{stderr}"
        );
        let (w, h, frames) = decode(&dir.join("run.gif"));
        assert_eq!((w, h), (640, 384));
        assert!(!frames.is_empty());
    }
    std::fs::remove_dir_all(&dir).ok();
}

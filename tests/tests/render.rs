//! `rlhps-agent render` on a tiny run trained by the real binary: the animated WebP decodes (with
//! image-rs's pure-Rust decoder, not the encoder's library), has the run's frames at the robot's
//! rate, and they differ as the robot moves; a folder with no checkpoint gets an error naming the
//! fix.

use std::io::Cursor;

use rlhps_tests::util::{agent, ok, test_dir};

#[test]
fn render_writes_an_animated_webp_of_the_trained_policy() {
    let dir = test_dir("render");
    let run = dir.join("run");
    let config = dir.join("tiny.toml");
    std::fs::write(
        &config,
        "env = \"hopper\"\nseed = 3\n[agent]\ntotal_timesteps = 512\n[agent.ppo]\nnum_steps = 256\nnum_minibatches = 4\nupdate_epochs = 1\n",
    )
    .unwrap();
    let run_s = run.to_str().unwrap();
    ok(agent(&[
        "train",
        "--run",
        run_s,
        "--config",
        config.to_str().unwrap(),
        "--quiet",
    ]));

    // Before any checkpoint: the error says what to do.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::copy(run.join("config.toml"), empty.join("config.toml")).unwrap();
    let o = agent(&["render", "--run", empty.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("train it first"), "{err}");

    let out = dir.join("video/policy.webp");
    let o = ok(agent(&[
        "render",
        "--run",
        run_s,
        "--out",
        out.to_str().unwrap(),
        "--max-steps",
        "120",
        "--width",
        "160",
        "--height",
        "120",
    ]));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("policy.webp"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let bytes = std::fs::read(&out).expect("the video");
    assert_eq!(&bytes[..4], b"RIFF");
    assert_eq!(&bytes[8..12], b"WEBP");
    let mut d = image_webp::WebPDecoder::new(Cursor::new(&bytes)).expect("a WebP");
    assert!(d.is_animated());
    assert_eq!(d.dimensions(), (160, 120));
    let n = d.num_frames() as usize;
    // Hopper draws every 4th step (31.25 fps): 120 steps or fewer (an early fall) give at most
    // 31 frames, and several at the least.
    assert!((4..=32).contains(&n), "{n} frames");
    let size = d.output_buffer_size().expect("a frame size");
    let mut frames: Vec<Vec<u8>> = Vec::new();
    let mut total_ms = 0u64;
    for _ in 0..n {
        let mut buf = vec![0u8; size];
        total_ms += u64::from(d.read_frame(&mut buf).expect("a frame"));
        frames.push(buf);
    }
    // 32 ms a frame (4 steps of 8 ms); the last one is shown once more for as long.
    assert!(
        total_ms >= 32 * (n as u64 - 1),
        "{total_ms} ms for {n} frames"
    );
    let mut distinct = frames.clone();
    distinct.dedup();
    assert!(
        distinct.len() >= 4,
        "only {} distinct frames",
        distinct.len()
    );
    // Not blank: the first frame has the floor and the robot, many colours.
    let mut colours: Vec<&[u8]> = frames[0].chunks(size / (160 * 120)).collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 50, "{} colours", colours.len());

    // Without --out: beside the checkpoint.
    ok(agent(&[
        "render",
        "--run",
        run_s,
        "--max-steps",
        "8",
        "--width",
        "64",
        "--height",
        "48",
    ]));
    assert!(run.join("policy.webp").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

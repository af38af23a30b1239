//! What a run folder says about its progress, read cheaply (the tail of `metrics.csv`, the config's
//! budget, the supervisor's pid, the agent's completion record), without trusting any marker file
//! another runner may write.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use rlhps_run::config::RunConfig;
use rlhps_run::dir;

/// The run's `agent.total_timesteps` and `agent.ppo.num_steps` from its `config.toml` (None: no
/// config yet, or not TOML). Only these two keys are read, the run config's defaults standing in
/// for missing ones, so a config written by a newer or older agent (other fields) still reads.
pub fn budget(run: &Path) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string(run.join(dir::CONFIG)).ok()?;
    let t: toml::Table = toml::from_str(&text).ok()?;
    let defaults = RunConfig::default().agent;
    let agent = t.get("agent");
    let int = |v: Option<&toml::Value>| {
        v.and_then(toml::Value::as_integer)
            .and_then(|v| u64::try_from(v).ok())
    };
    let total =
        int(agent.and_then(|a| a.get("total_timesteps"))).unwrap_or(defaults.total_timesteps);
    let num_steps = int(agent
        .and_then(|a| a.get("ppo"))
        .and_then(|p| p.get("num_steps")))
    .unwrap_or(defaults.ppo.num_steps as u64)
    .max(1);
    Some((total, num_steps))
}

/// The PPO updates of the run's budget (`total_timesteps / num_steps`, at least 1).
pub fn target_updates(run: &Path) -> Option<u64> {
    let (total, num_steps) = budget(run)?;
    Some(dir::updates_for(total, num_steps).max(1))
}

/// The step a run with no rollout besides its updates ends at: the agent trains
/// `total_timesteps / num_steps` whole iterations (CleanRL's floor), so PPO alone ends at
/// 999 424 of 1 000 000 with 2048-step rollouts. (A learned-reward run takes a rollout or two
/// more before its first weights, so its steps say nothing of its completion: [`is_complete`].)
pub fn target_steps(run: &Path) -> Option<u64> {
    let (_, num_steps) = budget(run)?;
    Some(target_updates(run)? * num_steps)
}

/// The last `global_step` in the run's `metrics.csv` (0 when there is none).
pub fn last_step(run: &Path) -> u64 {
    rlhps_run::metrics::last_step(&run.join(dir::METRICS))
}

/// The run's agent stated that it did every update of the run's budget
/// (`rlhps_run::dir::AGENT_DONE`). Steps in `metrics.csv` never make a run complete.
pub fn is_complete(run: &Path) -> bool {
    target_updates(run).is_some_and(|u| dir::is_complete(run, u))
}

/// Fraction of the budget done, in [0, 1].
pub fn fraction(run: &Path) -> f64 {
    match target_steps(run) {
        Some(t) if t > 0 => (last_step(run) as f64 / t as f64).min(1.0),
        _ => 0.0,
    }
}

/// The newest modification time of the files a live run keeps writing.
pub fn last_activity(run: &Path) -> Option<SystemTime> {
    [
        dir::METRICS,
        dir::PREDICTOR_STATUS,
        dir::LABELER_STATUS,
        dir::CHECKPOINT,
    ]
    .iter()
    .filter_map(|f| std::fs::metadata(run.join(f)).ok()?.modified().ok())
    .max()
}

/// Some process works on the run: its supervisor is alive, or an `rlhps-agent` is training it
/// (PPO alone has no supervisor; an agent told to stop may still be checkpointing).
pub fn running_elsewhere(run: &Path) -> bool {
    supervisor_alive(run) || agent_alive(run)
}

/// An `rlhps-agent` process has `--run` pointing at this folder.
pub fn agent_alive(run: &Path) -> bool {
    let Ok(want) = run.canonicalize() else {
        return false;
    };
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return false;
    };
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|n| n.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        if !args.first().is_some_and(|a| a.ends_with(b"rlhps-agent")) {
            continue;
        }
        let Some(i) = args.iter().position(|a| *a == b"--run") else {
            continue;
        };
        let Some(arg) = args.get(i + 1).and_then(|a| std::str::from_utf8(a).ok()) else {
            continue;
        };
        let mut path = PathBuf::from(arg);
        if path.is_relative() {
            let Ok(cwd) = std::fs::read_link(format!("/proc/{pid}/cwd")) else {
                continue;
            };
            path = cwd.join(path);
        }
        if path.canonicalize().is_ok_and(|p| p == want) && alive(pid) {
            return true;
        }
    }
    false
}

/// The run's supervisor (`deploy/supervisor.sh`) is alive.
pub fn supervisor_alive(run: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(run.join("pids/supervisor.pid")) else {
        return false;
    };
    let Ok(pid) = text.trim().parse::<u32>() else {
        return false;
    };
    alive(pid)
}

/// The process exists and is not a zombie (as deploy/lib.sh's `alive`).
pub fn alive(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rsplit_once(") ")
        .and_then(|(_, rest)| rest.split(' ').next());
    !matches!(state, None | Some("Z") | Some("X"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_budget_and_last_step() {
        let run = std::env::temp_dir().join(format!("rlhps-exp-progress-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        std::fs::create_dir_all(&run).unwrap();
        assert_eq!(target_steps(&run), None);
        assert!(!is_complete(&run));
        std::fs::write(run.join("config.toml"), "[agent]\ntotal_timesteps = 4096\n").unwrap();
        assert_eq!(target_steps(&run), Some(4096));
        let mut csv = String::from("global_step,wall_time,key,value\n");
        for s in (0..=2048).step_by(16) {
            csv.push_str(&format!("{s},1.0,charts/episodic_return,{s}.5\n"));
        }
        // A half-written last line must not count.
        csv.push_str("40");
        std::fs::write(run.join("metrics.csv"), &csv).unwrap();
        assert_eq!(last_step(&run), 2048);
        assert!(!is_complete(&run));
        assert!((fraction(&run) - 0.5).abs() < 1e-12);
        csv.push_str("96,1.0,charts/SPS,1\n");
        std::fs::write(run.join("metrics.csv"), &csv).unwrap();
        assert_eq!(last_step(&run), 4096);
        // Steps at the budget are not completion (a learned-reward run gets there with updates
        // left): only the agent's record is.
        assert!(!is_complete(&run));
        let record = |updates| dir::AgentDone {
            updates,
            of: 2,
            global_step: 4096,
            total_timesteps: 4096,
            finished_unix: 1,
        };
        dir::write_done(&run, &record(1)).unwrap();
        assert!(!is_complete(&run));
        dir::write_done(&run, &record(2)).unwrap();
        assert!(is_complete(&run));
        assert_eq!(target_updates(&run), Some(2));
        std::fs::write(run.join("config.toml"), "env = \"hopper\"\n").unwrap();
        // 1 000 000 / 2048 = 488 whole iterations.
        assert_eq!(target_steps(&run), Some(999_424));
        std::fs::write(
            run.join("config.toml"),
            "[agent]\ntotal_timesteps = 5000\n[agent.ppo]\nnum_steps = 1024\n",
        )
        .unwrap();
        assert_eq!(target_steps(&run), Some(4096));
        // A field this build does not know (a newer agent's config) does not hide the budget.
        std::fs::write(
            run.join("config.toml"),
            "[agent]\ntotal_timesteps = 5000\nsome_new_field = 1\n[agent.ppo]\nnum_steps = 1024\n",
        )
        .unwrap();
        assert_eq!(target_updates(&run), Some(4));
        let _ = std::fs::remove_dir_all(&run);
    }

    #[test]
    fn alive_knows_itself() {
        assert!(alive(std::process::id()));
        assert!(!alive(u32::MAX));
    }
}

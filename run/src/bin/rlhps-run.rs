//! `rlhps-run`: what a run folder says about its run, for `deploy/rlhps` (which keeps set-up,
//! dispatch and the supervisor) and for people: the processes, the labels, the page, the pacing,
//! the completion. It reads the files through `rlhps_run` (the same structs the processes write)
//! and never writes one. Standard library only for its arguments: three commands, no options
//! beyond the ones below.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use rlhps_run::dir::{self, RunDir};
use rlhps_run::metrics;

const USAGE: &str = "\
rlhps-run: what a run folder says about its run (read only).

Usage:
  rlhps-run status RUN_DIR        processes, labeler kind and page, pacing, completion, progress,
                                  and the predictor's and labeler's status files
  rlhps-run line RUN_DIR          one line: step, recent true return, labels, reward weights
  rlhps-run await-labeler RUN_DIR [--old-pid PID] [--timeout-secs S]
                                  waits until a labeler other than PID has reported; prints its
                                  page's URL (kind human). Exit 0: it reported; 78: the run stopped
                                  misconfigured (the reason on stderr); 1: the supervisor stopped;
                                  2: S seconds passed (default 60)
  rlhps-run --help";

/// The processes a run's supervisor keeps, in the order `status` lists them.
const PROCESSES: [&str; 4] = ["supervisor", "predictor", "labeler", "agent"];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() || args.iter().any(|a| a == "-h" || a == "--help") {
        println!("{USAGE}");
        return if args.is_empty() {
            ExitCode::from(2)
        } else {
            ExitCode::SUCCESS
        };
    }
    let (command, rest) = (args[0].as_str(), &args[1..]);
    let Some(run) = rest.first().map(RunDir::new) else {
        eprintln!("error: {command} needs the run folder (rlhps-run {command} RUN_DIR)\n\n{USAGE}");
        return ExitCode::from(2);
    };
    match command {
        "status" => status(&run),
        "line" => {
            println!("{}", line(&run));
            ExitCode::SUCCESS
        }
        "await-labeler" => match await_options(&rest[1..]) {
            Ok((old, timeout)) => await_labeler(&run, old, timeout),
            Err(e) => {
                eprintln!("error: {e}\n\n{USAGE}");
                ExitCode::from(2)
            }
        },
        other => {
            eprintln!("error: unknown command '{other}'\n\n{USAGE}");
            ExitCode::from(2)
        }
    }
}

/// The process exists and is not a zombie (`/proc/<pid>/stat`'s state; a zombie still answers
/// `kill -0`).
fn alive(pid: Option<u32>) -> bool {
    let Some(pid) = pid else { return false };
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    stat.rsplit_once(") ")
        .and_then(|(_, rest)| rest.split(' ').next())
        .is_some_and(|state| state != "Z" && state != "X")
}

/// Step, recent true return, labels and weights version, from whichever files exist yet.
fn line(run: &RunDir) -> String {
    let step = metrics::last_of(&run.metrics(), "charts/learning_rate").map_or(0, |(s, _)| s);
    let ret = match metrics::last_of(&run.metrics(), "charts/recent_return") {
        Some((_, r)) if r.is_finite() => format!("{r:.1}"),
        _ => "n/a".to_owned(),
    };
    let p = run.read_predictor_status().unwrap_or_default();
    format!(
        "[rlhps] step {step}  recent true return {ret}  labels {}  reward weights v{}",
        p.labels, p.weights_version
    )
}

fn status(run: &RunDir) -> ExitCode {
    if !run.config().is_file() {
        eprintln!(
            "error: {} is not a run folder (no config.toml): give the folder of a run, e.g. runs/<name>",
            run.path().display()
        );
        return ExitCode::FAILURE;
    }
    for name in PROCESSES {
        let pid = run.pid_of(name);
        match pid {
            Some(p) if alive(pid) => println!("{name:<10} running (pid {p})"),
            _ => println!("{name:<10} stopped"),
        }
    }
    println!(
        "labeler kind: {}",
        run.labeler_kind().unwrap_or_else(|| "n/a".to_owned())
    );
    let labeler = run.read_labeler_status();
    if let Some(url) = labeler.as_ref().and_then(|s| s.url.as_deref())
        && alive(run.pid_of("labeler"))
    {
        println!("labeling page: {url}");
    }
    if let Some(reason) = run.fatal() {
        println!("stopped, misconfigured: {reason}");
    }
    if let Some(pace) = run.read_agent_pace().filter(|p| p.waiting) {
        println!(
            "agent waiting for labels: {} of {} due",
            pace.labels_made, pace.due
        );
    }
    if run.read_done().is_some() {
        println!("complete: the agent did every update of its budget (agent-done.json)");
    } else {
        println!(
            "not complete: the agent has updates left (deploy/rlhps run --run {} continues it)",
            run.path().display()
        );
    }
    println!("{}", line(run));
    for (name, file) in [
        ("predictor", dir::PREDICTOR_STATUS),
        ("labeler", dir::LABELER_STATUS),
    ] {
        if let Ok(text) = std::fs::read_to_string(run.file(file)) {
            println!("{name}:\n{}", text.trim_end());
        }
    }
    ExitCode::SUCCESS
}

fn await_options(args: &[String]) -> Result<(Option<u32>, Duration), String> {
    let (mut old, mut timeout) = (None, Duration::from_secs(60));
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let value = it.next().ok_or_else(|| format!("{a} needs a value"))?;
        match a.as_str() {
            // An empty old pid (no labeler ran before) is none.
            "--old-pid" if value.is_empty() => old = None,
            "--old-pid" => {
                old = Some(
                    value
                        .parse()
                        .map_err(|_| format!("--old-pid takes a process id, not '{value}'"))?,
                )
            }
            "--timeout-secs" => {
                let s: f64 = value
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s >= 0.0)
                    .ok_or_else(|| format!("--timeout-secs takes seconds >= 0, not '{value}'"))?;
                timeout = Duration::from_secs_f64(s);
            }
            other => return Err(format!("unknown option '{other}' for await-labeler")),
        }
    }
    Ok((old, timeout))
}

/// Waits for a labeler (not `old`) whose status file carries its own pid: it opened its ports
/// and answers. A fatal file stops the wait (after the supervisor has exited, up to 10 s, so the
/// run is down when the caller reports it).
fn await_labeler(run: &RunDir, old: Option<u32>, timeout: Duration) -> ExitCode {
    let start = Instant::now();
    let fatal = |run: &RunDir| {
        let reason = run.fatal()?;
        let t = Instant::now();
        while alive(run.pid_of("supervisor")) && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(100));
        }
        Some(reason)
    };
    loop {
        if let Some(reason) = fatal(run) {
            eprintln!("{reason}");
            return ExitCode::from(dir::EXIT_CONFIG);
        }
        let pid = run.pid_of("labeler");
        if let (Some(p), Some(s)) = (pid, run.read_labeler_status())
            && Some(p) != old
            && s.pid == p
        {
            if let Some(url) = s.url {
                println!("{url}");
            }
            return ExitCode::SUCCESS;
        }
        if !alive(run.pid_of("supervisor")) {
            if let Some(reason) = fatal(run) {
                eprintln!("{reason}");
                return ExitCode::from(dir::EXIT_CONFIG);
            }
            return ExitCode::FAILURE;
        }
        if start.elapsed() >= timeout {
            return ExitCode::from(2);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

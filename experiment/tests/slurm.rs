//! `deploy/rlhps experiment GRID --slurm` on a real single-node Slurm cluster that the test starts
//! itself (as root, no systemd: munged, slurmctld and slurmd with their ports, state and logs in a
//! temporary folder, as `reference/slurm-local.md` verified), and stops again even when the test
//! fails ([`Cluster`]'s `Drop`). The smoke grid (fewer steps, one seed) runs as one job array to
//! the end; every run is complete with its summaries; a second submission submits nothing;
//! `--status` shows the array's tasks. A run that fails in its task, and a task killed under its
//! run, are recorded as failed with their reasons. `--no-wait` returns while the array is queued,
//! and a later `--status` and submission see how its tasks ended. On a cluster with neither the
//! job-completion log nor accounting storage (`sacct` then knows nothing), a task that ended
//! without a word is recorded as failed, naming where the runner looked, and its state is
//! `unknown`.

mod common;

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use common::{attempts, output, proc_state, repo, test_dir, text};

/// The Slurm and munge programs, found on PATH or in the sbin folders Debian puts them in.
fn program(name: &str) -> PathBuf {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let dirs = std::env::split_paths(&path).chain(["/usr/sbin", "/sbin"].map(PathBuf::from));
    for d in dirs {
        let p = d.join(name);
        if p.is_file() {
            return p;
        }
    }
    panic!(
        "{name} is not installed: run deploy/rlhps setup (it installs Debian's slurmctld slurmd munge), then this test again"
    );
}

/// Two distinct free local ports (both held while asked for, so they differ).
fn free_ports() -> (u16, u16) {
    let bind = || TcpListener::bind("127.0.0.1:0").expect("a free local port");
    let (a, b) = (bind(), bind());
    let port = |l: &TcpListener| l.local_addr().expect("a bound port").port();
    (port(&a), port(&b))
}

/// A throwaway single-node Slurm cluster. Dropping it cancels its jobs, waits for them to leave
/// the queue, then stops slurmd, slurmctld and munged (by their pids) and removes its folder.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    slurmctld: Option<Child>,
    slurmd: Option<Child>,
    munged_pid: Option<i32>,
}

impl Cluster {
    /// A cluster whose slurmctld keeps the job-completion log (`jobcomp/filetxt`).
    fn start(dir: &Path) -> Cluster {
        Self::start_with(dir, true)
    }

    /// A cluster with (`jobcomp`) or without the job-completion log; never with accounting
    /// storage (no slurmdbd), so `sacct` answers only that accounting is disabled.
    fn start_with(dir: &Path, jobcomp: bool) -> Cluster {
        // SAFETY: geteuid(2) has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        assert!(
            root,
            "the Slurm test starts its own cluster with SlurmUser=root: run it as root (CI does)"
        );
        let (mungekey, munged) = (program("mungekey"), program("munged"));
        let (slurmctld, slurmd) = (program("slurmctld"), program("slurmd"));
        for p in ["sbatch", "squeue", "scontrol", "sinfo", "scancel"] {
            program(p);
        }
        let _ = std::fs::remove_dir_all(dir);
        for sub in ["munge", "state", "spool", "log"] {
            std::fs::create_dir_all(dir.join(sub)).expect("creating the cluster's folders");
        }
        // munged needs a socket folder others can enter.
        for d in [dir.to_path_buf(), dir.join("munge")] {
            let mut perm = std::fs::metadata(&d).unwrap().permissions();
            std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o755);
            std::fs::set_permissions(&d, perm).unwrap();
        }
        let m = dir.join("munge");
        let key = m.join("munge.key");
        let o = Command::new(&mungekey)
            .arg("-c")
            .arg("-k")
            .arg(&key)
            .args(["-b", "1024"])
            .output()
            .expect("running mungekey");
        assert!(o.status.success(), "mungekey: {}", text(&o));
        let mut cluster = Cluster {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
            slurmctld: None,
            slurmd: None,
            munged_pid: None,
        };
        // munged forks into the background and writes its pid file.
        let o = Command::new(&munged)
            .arg(format!("--key-file={}", key.display()))
            .arg(format!("--socket={}", m.join("munge.socket").display()))
            .arg(format!("--pid-file={}", m.join("munged.pid").display()))
            .arg(format!("--log-file={}", m.join("munged.log").display()))
            .arg(format!("--seed-file={}", m.join("munged.seed").display()))
            .output()
            .expect("running munged");
        assert!(o.status.success(), "munged: {}", text(&o));
        cluster.munged_pid = std::fs::read_to_string(m.join("munged.pid"))
            .ok()
            .and_then(|t| t.trim().parse().ok());
        std::fs::write(&cluster.conf, slurm_conf(dir, jobcomp)).expect("writing slurm.conf");
        cluster.slurmctld = Some(cluster.daemon(&slurmctld, &[], "slurmctld.out"));
        cluster.slurmd = Some(cluster.daemon(&slurmd, &["-N", "n1"], "slurmd.out"));
        cluster.await_ready();
        cluster
    }

    /// Starts a daemon in the foreground of its own session (`setsid ... -D -f slurm.conf`).
    fn daemon(&self, exe: &Path, extra: &[&str], log: &str) -> Child {
        let out = std::fs::File::create(self.dir.join("log").join(log)).expect("a daemon log");
        let mut c = Command::new(exe);
        c.arg("-D")
            .args(extra)
            .arg("-f")
            .arg(&self.conf)
            .env("SLURM_CONF", &self.conf)
            .stdin(Stdio::null())
            .stdout(out.try_clone().expect("a daemon log"))
            .stderr(out);
        // SAFETY: setsid(2) is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut c, || {
                if libc::setsid() < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        c.spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()))
    }

    /// A Slurm client command against this cluster.
    fn cmd(&self, name: &str) -> Command {
        let mut c = Command::new(program(name));
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["slurmctld.log", "slurmd.log", "slurmctld.out", "slurmd.out"] {
            let t = std::fs::read_to_string(self.dir.join("log").join(f)).unwrap_or_default();
            let lines: Vec<&str> = t.lines().collect();
            let tail = &lines[lines.len().saturating_sub(15)..];
            s.push_str(&format!("--- {f}\n{}\n", tail.join("\n")));
        }
        s
    }

    /// Waits until `scontrol ping` says UP and the node is idle (about a second here).
    fn await_ready(&mut self) {
        let t = Instant::now();
        loop {
            let exited = [
                ("slurmctld", &mut self.slurmctld),
                ("slurmd", &mut self.slurmd),
            ]
            .into_iter()
            .find_map(|(name, d)| match d.as_mut().map(Child::try_wait) {
                Some(Ok(Some(st))) => Some(format!("{name} exited ({st})")),
                _ => None,
            });
            if let Some(e) = exited {
                panic!("{e} while starting:\n{}", self.logs());
            }
            let up = self
                .cmd("scontrol")
                .arg("ping")
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("UP"));
            let idle = up
                && self
                    .cmd("sinfo")
                    .args(["-h", "-o", "%T"])
                    .output()
                    .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle");
            if idle {
                return;
            }
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "the Slurm cluster did not come up in 60 s:\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// The configuration `reference/slurm-local.md` verified, with free ports, this folder, and this
/// machine's CPUs and memory (as `slurmd -C` reports them); without `jobcomp`, no job-completion
/// log.
fn slurm_conf(dir: &Path, jobcomp: bool) -> String {
    let hw = Command::new(program("slurmd"))
        .arg("-C")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default();
    let field = |k: &str| -> Option<u64> {
        hw.split_whitespace()
            .find_map(|kv| kv.strip_prefix(k)?.strip_prefix('=')?.parse().ok())
    };
    let cpus = field("CPUs").unwrap_or(2);
    let sockets = field("SocketsPerBoard").unwrap_or(1);
    let cores = field("CoresPerSocket").unwrap_or(cpus);
    let threads = field("ThreadsPerCore").unwrap_or(1);
    // RealMemory above the real total drains the node: 1 GiB under it.
    let mem = field("RealMemory")
        .unwrap_or(4096)
        .saturating_sub(1024)
        .max(512);
    let d = dir.display();
    let (ctld, slurmd) = free_ports();
    let jobcomp = if jobcomp {
        format!("JobCompType=jobcomp/filetxt\nJobCompLoc={d}/jobcomp.txt")
    } else {
        "JobCompType=jobcomp/none".to_string()
    };
    format!(
        "ClusterName=rlhpstest
SlurmctldHost=localhost
SlurmctldPort={ctld}
SlurmdPort={slurmd}
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket={d}/munge/munge.socket
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
{jobcomp}
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd.log
MailProg=/bin/true
ReturnToService=2
NodeName=n1 NodeHostname=localhost NodeAddr=127.0.0.1 CPUs={cpus} Sockets={sockets} CoresPerSocket={cores} ThreadsPerCore={threads} RealMemory={mem}
PartitionName=debug Nodes=n1 Default=YES MaxTime=INFINITE State=UP
"
    )
}

fn alive(pid: i32) -> bool {
    proc_state(pid).is_some_and(|st| st != 'Z' && st != 'X')
}

fn stop_pid(pid: i32, what: &str) {
    // SAFETY: kill(2) of a daemon this test started.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let t = Instant::now();
    while alive(pid) && t.elapsed() < Duration::from_secs(15) {
        std::thread::sleep(Duration::from_millis(100));
    }
    if alive(pid) {
        eprintln!("{what} (pid {pid}) did not stop on SIGTERM: SIGKILL");
        // SAFETY: as above.
        unsafe { libc::kill(pid, libc::SIGKILL) };
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Running jobs outlive the daemons (slurmstepd detaches): cancel them first and wait
        // until the queue is empty.
        if self.slurmctld.is_some() {
            let _ = self.cmd("scancel").args(["-u", "root"]).output();
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(60) {
                let empty = self
                    .cmd("squeue")
                    .arg("-h")
                    .output()
                    .map(|o| !o.status.success() || o.stdout.is_empty())
                    .unwrap_or(true);
                if empty {
                    break;
                }
                std::thread::sleep(Duration::from_millis(200));
            }
        }
        for (name, d) in [
            ("slurmd", self.slurmd.take()),
            ("slurmctld", self.slurmctld.take()),
        ] {
            if let Some(mut c) = d {
                if let Ok(pid) = i32::try_from(c.id()) {
                    stop_pid(pid, name);
                }
                let _ = c.wait();
            }
        }
        if let Some(p) = self.munged_pid.take() {
            stop_pid(p, "munged");
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        } else {
            eprintln!("the Slurm cluster's folder is kept: {}", self.dir.display());
        }
    }
}

/// The shipped smoke grid with a smaller budget and one seed: both kinds of run (PPO alone and
/// the three-process pipeline), quickly.
fn small_smoke_grid(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("deploy/experiments/smoke.toml"))
        .expect("reading deploy/experiments/smoke.toml");
    let mut t: toml::Table = toml::from_str(&text).expect("smoke.toml");
    t.insert("steps".into(), toml::Value::Integer(6 * 1024));
    t.insert("seeds".into(), toml::Value::Array(vec![1.into()]));
    let p = dir.join("smoke.toml");
    std::fs::write(&p, toml::to_string(&t).unwrap()).unwrap();
    p
}

fn deploy_in(cluster: &Cluster, grid: &Path, extra: &[&str]) -> Command {
    let mut c = common::experiment(grid, extra);
    c.env("SLURM_CONF", &cluster.conf);
    c
}

/// The pid of the `rlhps-experiment run-one` of task `index` of the grid in `folder`.
fn run_one_pid(folder: &Path, index: usize) -> Option<i32> {
    let folder = folder.to_str()?.as_bytes();
    let index = index.to_string();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|p| {
        let pid: i32 = p.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        let ours = args.contains(&&b"run-one"[..])
            && args.contains(&folder)
            && args
                .windows(2)
                .any(|w| w[0] == b"--index" && w[1] == index.as_bytes());
        ours.then_some(pid)
    })
}

/// Some process has `path` in its command line.
fn any_process_names(path: &Path) -> bool {
    let Some(want) = path.to_str().map(str::as_bytes) else {
        return false;
    };
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return false;
    };
    procs.flatten().any(|p| {
        p.file_name()
            .to_str()
            .is_some_and(|n| n.parse::<u32>().is_ok())
            && std::fs::read(p.path().join("cmdline"))
                .is_ok_and(|c| c.split(|b| *b == 0).any(|a| a == want))
    })
}

#[test]
fn smoke_grid_runs_as_one_slurm_job_array() {
    let root = test_dir("slurm");
    let cluster = Cluster::start(&root.join("cluster"));
    let grid = small_smoke_grid(&root);
    let folder = root.join("runs");
    let results = root.join("results");
    let deploy = |extra: &[&str]| -> Output {
        let f = ["--folder", folder.to_str().unwrap()];
        output(deploy_in(&cluster, &grid, &[&f[..], extra].concat()))
    };
    let res = ["--results", results.to_str().unwrap()];

    let out = deploy(&[&["--slurm", "--partition", "debug"][..], &res[..]].concat());
    let log = text(&out);
    assert!(out.status.success(), "{log}\n{}", cluster.logs());
    assert!(log.contains("submitted Slurm job array"), "{log}");
    let jobs: Value = serde_json::from_str(
        &std::fs::read_to_string(folder.join(".experiment/slurm.json")).unwrap(),
    )
    .unwrap();
    let jobs = jobs["jobs"].as_array().unwrap().clone();
    assert_eq!(jobs.len(), 1, "{jobs:?}");
    let id = jobs[0]["id"].as_str().unwrap().to_string();
    assert_eq!(jobs[0]["partition"], "debug");
    let runs = ["hopper__ppo__s1", "hopper__rlhps-48__s1"];
    assert_eq!(jobs[0]["tasks"].as_object().unwrap().len(), runs.len());

    for (task, run) in runs.iter().enumerate() {
        let dir = folder.join(run);
        // The same run folder and summaries as the local runner leaves.
        assert!(dir.join("checkpoint.safetensors").is_file(), "{run}");
        assert!(dir.join("summary.json").is_file(), "{run}: {log}");
        let p = results.join("smoke").join(format!("{run}.json"));
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(s["name"], *run);
        assert!(s["final_return"].as_f64().unwrap() > 0.0, "{s}");
        assert!(
            s["config"]
                .as_str()
                .unwrap()
                .contains("total_timesteps = 6144")
        );
        // One attempt, made by the array task whose id is the run's index in the grid.
        let a = attempts(&folder, run);
        assert_eq!(a.len(), 1, "{run}: {a:?}");
        assert_eq!(a[0]["outcome"], "done", "{run}: {a:?}");
        assert_eq!(a[0]["slurm"], format!("{id}_{task}"), "{run}: {a:?}");
        // The task's output is kept beside its batch script.
        let outs: Vec<PathBuf> = std::fs::read_dir(folder.join(".experiment/slurm"))
            .unwrap()
            .flatten()
            .map(|e| e.path().join(format!("{id}_{task}.out")))
            .filter(|p| p.is_file())
            .collect();
        assert_eq!(outs.len(), 1, "{run}: no {id}_{task}.out");
    }
    let pipeline = folder.join("hopper__rlhps-48__s1/summary.json");
    let s: Value = serde_json::from_str(&std::fs::read_to_string(pipeline).unwrap()).unwrap();
    assert!(s["labels"]["scaled"].as_u64().unwrap() > 0, "{s}");

    // The job-completion log recorded both tasks as completed.
    let comp = std::fs::read_to_string(cluster.dir.join("jobcomp.txt")).unwrap_or_default();
    for task in 0..runs.len() {
        assert!(
            comp.lines()
                .any(|l| l.contains(&format!("ArrayJobId={id} "))
                    && l.contains(&format!("ArrayTaskId={task} "))
                    && l.contains("JobState=COMPLETED")),
            "{comp}"
        );
    }

    // `--status` reads the same folders and names the array.
    let st = deploy(&["--status"]);
    let s = text(&st);
    assert!(st.status.success(), "{s}");
    assert!(s.contains("2 done, 0 running, 0 failed, 0 left"), "{s}");
    assert!(s.contains(&format!("Slurm job {id}: 2 COMPLETED")), "{s}");

    // A second submission submits nothing.
    let out = deploy(&[&["--slurm"][..], &res[..]].concat());
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("nothing to submit"), "{log}");
    let again: Value = serde_json::from_str(
        &std::fs::read_to_string(folder.join(".experiment/slurm.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(again["jobs"].as_array().unwrap().len(), 1);
    let q = cluster.cmd("squeue").arg("-h").output().unwrap();
    assert!(q.stdout.is_empty(), "{}", text(&q));
    for run in runs {
        assert_eq!(attempts(&folder, run).len(), 1, "{run}");
    }
    drop(cluster);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_failed_run_and_a_killed_task_are_recorded_as_failed() {
    let root = test_dir("slurm-fail");
    let cluster = Cluster::start(&root.join("cluster"));
    let folder = root.join("runs");
    // Task 0: a run folder whose config is broken (`deploy/rlhps run` refuses it); task 1: PPO
    // with a budget it will not reach before the test kills its task.
    let grid = common::broken_and_ppo_grid(&root, 10_000_000);
    let results = root.join("results");
    let mut submitter = deploy_in(
        &cluster,
        &grid,
        &["--slurm", "--results", results.to_str().unwrap()],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("starting deploy/rlhps experiment --slurm");
    let ppo = folder.join("hopper__ppo__s1");
    // Wait until the PPO task trains (a checkpoint written), then look at it and kill it.
    let t = Instant::now();
    while !ppo.join("checkpoint.safetensors").is_file() {
        if let Ok(Some(st)) = submitter.try_wait() {
            let out = submitter.wait_with_output().unwrap();
            panic!("the submitter exited ({st}) first: {}", text(&out));
        }
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "the PPO task never checkpointed:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let st = deploy_in(&cluster, &grid, &["--status"]).output().unwrap();
    let s = text(&st);
    assert!(s.contains("running  hopper__ppo__s1"), "{s}");
    assert!(s.contains("_1 RUNNING)"), "{s}");
    assert!(s.contains("failed   hopper__rlhp-16__s1"), "{s}");
    let pid = run_one_pid(&folder, 1).expect("the PPO task's run-one");
    // SAFETY: kill(2) of the run-one process this test's cluster runs.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let out = submitter.wait_with_output().expect("the submitter");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(log.contains("2 run(s) failed"), "{log}");

    let jobs: Value = serde_json::from_str(
        &std::fs::read_to_string(folder.join(".experiment/slurm.json")).unwrap(),
    )
    .unwrap();
    let id = jobs["jobs"][0]["id"].as_str().unwrap().to_string();
    // The run that failed said why itself.
    let a = attempts(&folder, "hopper__rlhp-16__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "failed");
    assert_eq!(a[0]["slurm"], format!("{id}_0"));
    let reason = a[0]["reason"].as_str().unwrap();
    assert!(reason.contains("config"), "{reason}");
    // The killed task's run could not: the submitter recorded what Slurm said.
    let a = attempts(&folder, "hopper__ppo__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "failed");
    let reason = a[0]["reason"].as_str().unwrap();
    assert!(
        reason.contains(&format!("Slurm task {id}_1 ended"))
            && reason.contains("while its run was going"),
        "{reason}"
    );
    // The agent the killed run-one left (proctrack/linuxproc loses an orphan) got SIGTERM from
    // its parent's death and stops after its iteration; until then the run counts as running.
    let t = Instant::now();
    while any_process_names(&ppo) {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "a process of {} did not stop",
            ppo.display()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let st = deploy_in(&cluster, &grid, &["--status"]).output().unwrap();
    let s = text(&st);
    assert!(s.contains("0 done, 0 running, 2 failed, 0 left"), "{s}");
    assert!(s.contains(&format!("(Slurm {id}_0 FAILED)")), "{s}");
    drop(cluster);
    let _ = std::fs::remove_dir_all(&root);
}

/// The job arrays submitted for the grid in `folder` (`.experiment/slurm.json`).
fn slurm_jobs(folder: &Path) -> Vec<Value> {
    let p = folder.join(".experiment/slurm.json");
    let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let v: Value = serde_json::from_str(&t).expect("slurm.json");
    v["jobs"].as_array().cloned().unwrap_or_default()
}

/// `<job>_<task>|<state>` of each task of job `id` that `squeue` still lists.
fn queued(cluster: &Cluster, id: &str) -> Vec<String> {
    let o = cluster
        .cmd("squeue")
        .args(["-h", "-r", "-o", "%i|%T", "-j", id])
        .output()
        .expect("running squeue");
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

/// Waits until `squeue` lists no task of job `id`.
fn await_gone(cluster: &Cluster, id: &str, secs: u64) {
    let t = Instant::now();
    while !queued(cluster, id).is_empty() {
        assert!(
            t.elapsed() < Duration::from_secs(secs),
            "job {id} still queued after {secs} s: {:?}\n{}",
            queued(cluster, id),
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn no_wait_returns_at_once_and_later_invocations_see_the_outcomes() {
    let root = test_dir("slurm-no-wait");
    let cluster = Cluster::start(&root.join("cluster"));
    let folder = root.join("runs");
    // Task 0 fails in its task (a broken config), task 1 trains PPO for two updates.
    let grid = common::broken_and_ppo_grid(&root, 2048);
    let results = root.join("results");
    let res = ["--results", results.to_str().unwrap()];
    let ppo = folder.join("hopper__ppo__s1");

    let out = output(deploy_in(
        &cluster,
        &grid,
        &[&["--slurm", "--no-wait"][..], &res[..]].concat(),
    ));
    let log = text(&out);
    // Back before the array ended: the PPO task still queued or running, its run not complete.
    let jobs = slurm_jobs(&folder);
    assert_eq!(jobs.len(), 1, "{jobs:?}");
    let id = jobs[0]["id"].as_str().unwrap().to_string();
    let live = queued(&cluster, &id);
    assert!(out.status.success(), "{log}\n{}", cluster.logs());
    assert!(
        live.iter().any(|l| l.starts_with(&format!("{id}_1|"))),
        "--no-wait waited: {live:?}\n{log}"
    );
    assert!(!ppo.join("agent-done.json").exists(), "{log}");
    assert!(
        log.contains(&format!("submitted Slurm job array {id}; see it with")),
        "{log}"
    );

    // Nobody waits; the tasks end on their own, and `--status` reads how from Slurm and the runs.
    await_gone(&cluster, &id, 240);
    let st = output(deploy_in(&cluster, &grid, &["--status"]));
    let s = text(&st);
    assert!(st.status.success(), "{s}");
    assert!(s.contains("1 done, 0 running, 1 failed, 0 left"), "{s}");
    assert!(
        s.contains("failed   hopper__rlhp-16__s1") && s.contains(&format!("(Slurm {id}_0 FAILED)")),
        "{s}"
    );
    assert!(
        s.contains(&format!("Slurm job {id}: 1 COMPLETED, 1 FAILED")),
        "{s}"
    );
    let a = attempts(&folder, "hopper__ppo__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "done", "{a:?}");
    assert_eq!(a[0]["slurm"], format!("{id}_1"), "{a:?}");
    assert!(results.join("bad/hopper__ppo__s1.json").is_file());
    let a = attempts(&folder, "hopper__rlhp-16__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "failed", "{a:?}");
    assert!(a[0]["reason"].as_str().unwrap().contains("config"), "{a:?}");

    // A later submission sees them too: the complete run stays, only the failed one goes again.
    let out = output(deploy_in(
        &cluster,
        &grid,
        &[&["--slurm"][..], &res[..]].concat(),
    ));
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("1 run(s) failed: hopper__rlhp-16__s1"),
        "{log}"
    );
    let jobs = slurm_jobs(&folder);
    assert_eq!(jobs.len(), 2, "{jobs:?}");
    let tasks = jobs[1]["tasks"].as_object().unwrap();
    assert_eq!(tasks.len(), 1, "{jobs:?}");
    assert_eq!(tasks["0"], "hopper__rlhp-16__s1", "{jobs:?}");
    assert_eq!(attempts(&folder, "hopper__ppo__s1").len(), 1);
    assert_eq!(attempts(&folder, "hopper__rlhp-16__s1").len(), 2);
    drop(cluster);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn without_accounting_a_task_that_ended_unseen_is_failed_and_its_state_unknown() {
    let root = test_dir("slurm-no-accounting");
    let cluster = Cluster::start_with(&root.join("cluster"), false);
    // No job-completion log and no accounting storage: once a task leaves squeue, the runner
    // asks sacct, which knows nothing.
    let o = cluster
        .cmd("sacct")
        .args(["-n", "-P", "-X", "-j", "1"])
        .output()
        .expect("running sacct");
    assert!(
        !o.status.success() && text(&o).contains("disabled"),
        "sacct answers here: {}",
        text(&o)
    );
    let folder = root.join("runs");
    // Task 0: PPO for two updates; task 1 (one task at a time) waits in the queue until the
    // test cancels it, so it ends without its run ever starting or saying a word.
    let grid = common::grid_file(&root, "quiet", 2048, "\"ppo\", \"rlhp-16\"", "");
    let results = root.join("results");
    let args = [
        "--slurm",
        "--jobs",
        "1",
        "--results",
        results.to_str().unwrap(),
    ];
    let mut submitter = deploy_in(&cluster, &grid, &args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting deploy/rlhps experiment --slurm");
    let t = Instant::now();
    let id = loop {
        if let Some(j) = std::fs::read_to_string(folder.join(".experiment/slurm.json"))
            .ok()
            .and_then(|_| slurm_jobs(&folder).first().cloned())
        {
            break j["id"].as_str().unwrap().to_string();
        }
        if let Ok(Some(st)) = submitter.try_wait() {
            let out = submitter.wait_with_output().unwrap();
            panic!("the submitter exited ({st}) first: {}", text(&out));
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no submission");
        std::thread::sleep(Duration::from_millis(100));
    };
    let tasks = slurm_jobs(&folder)[0]["tasks"].clone();
    assert_eq!(tasks.as_object().map(|t| t.len()), Some(2), "{tasks}");
    let live = queued(&cluster, &id);
    assert!(live.contains(&format!("{id}_1|PENDING")), "{live:?}");
    let o = cluster
        .cmd("scancel")
        .arg(format!("{id}_1"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let out = submitter.wait_with_output().expect("the submitter");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    assert!(
        log.contains("1 run(s) failed: hopper__rlhp-16__s1"),
        "{log}"
    );

    // Slurm's word on task 1 is lost, so the runner cannot tell a cancel from a crash: failed
    // (the same command submits it again), saying where it looked.
    let a = attempts(&folder, "hopper__rlhp-16__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "failed", "{a:?}");
    assert_eq!(a[0]["slurm"], format!("{id}_1"), "{a:?}");
    let reason = a[0]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with(&format!(
            "Slurm task {id}_1 ended with no record in squeue, the job-completion log or sacct before its run started"
        )),
        "{reason}"
    );
    // The run that ended by itself says so; no record is needed.
    let a = attempts(&folder, "hopper__ppo__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "done", "{a:?}");
    let st = output(deploy_in(&cluster, &grid, &["--status"]));
    let s = text(&st);
    assert!(st.status.success(), "{s}");
    assert!(s.contains("1 done, 0 running, 1 failed, 0 left"), "{s}");
    assert!(s.contains(&format!("(Slurm {id}_1 unknown)")), "{s}");
    assert!(s.contains(&format!("Slurm job {id}: 2 unknown")), "{s}");
    drop(cluster);
    let _ = std::fs::remove_dir_all(&root);
}

//! The grid file: conditions, run order, configs, committed summaries.
use super::*;

#[test]
fn parses_the_papers_conditions() {
    assert_eq!(Condition::parse("ppo").unwrap(), Condition::Ppo);
    assert_eq!(
        Condition::parse("rlhp-700").unwrap(),
        Condition::Pipeline {
            kind: LabelerKind::Oracle,
            labels: 700,
            predict_share: None,
            teacher: None
        }
    );
    assert_eq!(
        Condition::parse("rlhps-1400").unwrap(),
        Condition::Pipeline {
            kind: LabelerKind::Scaled,
            labels: 1400,
            predict_share: None,
            teacher: None
        }
    );
    assert_eq!(
        Condition::parse("demo30-1400").unwrap(),
        Condition::Pipeline {
            kind: LabelerKind::Estimator,
            labels: 1400,
            predict_share: Some(0.3),
            teacher: None
        }
    );
    for bad in [
        "rlhp",
        "rlhp-0",
        "rlhpx-700",
        "demo-1400",
        "demo100-1400",
        "ppo-1",
    ] {
        assert!(Condition::parse(bad).is_err(), "{bad}");
    }
}

#[test]
fn demo_conditions_pass_the_estimator_through_the_config() {
    let t = Condition::parse("demo50-1400").unwrap().config_fields();
    let text = toml::to_string(&t).unwrap();
    let back: toml::Table = toml::from_str(&text).unwrap();
    assert_eq!(back["labeler"]["kind"].as_str(), Some("estimator"));
    assert_eq!(
        back["labeler"]["estimator"]["base"].as_str(),
        Some("scaled")
    );
    assert_eq!(
        back["labeler"]["estimator"]["predict_share"].as_float(),
        Some(0.5)
    );
}

#[test]
fn a_condition_can_name_a_teacher_preset() {
    for preset in TEACHER_PRESETS {
        let c = Condition::parse(&format!("rlhps-1400-{preset}")).unwrap();
        assert_eq!(
            c,
            Condition::Pipeline {
                kind: LabelerKind::Scaled,
                labels: 1400,
                predict_share: None,
                teacher: Some(preset)
            }
        );
        let text = toml::to_string(&c.config_fields()).unwrap();
        let back: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(back["labeler"]["teacher"]["preset"].as_str(), Some(preset));
    }
    assert_eq!(
        Condition::parse("rlhp-700-mistake").unwrap(),
        Condition::Pipeline {
            kind: LabelerKind::Oracle,
            labels: 700,
            predict_share: None,
            teacher: Some("mistake")
        }
    );
    let demo = Condition::parse("demo30-1400-myopic")
        .unwrap()
        .config_fields();
    assert_eq!(
        demo["labeler"]["teacher"]["preset"].as_str(),
        Some("myopic")
    );
    assert_eq!(demo["labeler"]["kind"].as_str(), Some("estimator"));
    // Without a teacher nothing is set for rlhp and rlhps (today's configs).
    assert!(
        Condition::parse("rlhps-1400")
            .unwrap()
            .config_fields()
            .is_empty()
    );
    for bad in [
        "rlhp-1400-noisy-slider",
        "rlhps-1400-sloppy",
        "rlhps-1400-",
        "ppo-stoc",
        "rlhps-stoc",
    ] {
        let e = Condition::parse(bad).unwrap_err().to_string();
        assert!(e.contains("noisy-slider"), "{bad}: {e}");
    }
    // A run folder name keeps the whole condition.
    let s = RunSpec::from_name("hopper__rlhps-1400-noisy-slider__s2").unwrap();
    assert_eq!(s.condition, "rlhps-1400-noisy-slider");
    assert!(matches!(
        s.parsed(),
        Condition::Pipeline {
            teacher: Some("noisy-slider"),
            ..
        }
    ));
}

#[test]
fn a_committed_summary_stands_for_a_run_whose_folder_is_gone() {
    let root = std::env::temp_dir().join(format!("rlhps-grid-kept-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("results/g")).unwrap();
    let file = root.join("g.toml");
    std::fs::write(
        &file,
        "name = \"g\"\nfolder = \"runs/g\"\nsteps = 4096\nrobots = [\"hopper\"]\nconditions = [\"ppo\"]\nseeds = [1, 2]\n",
    )
    .unwrap();
    let g = Grid::load(&file, &root).unwrap();
    std::fs::write(root.join("results/g/hopper__ppo__s1.json"), "{}").unwrap();
    assert!(g.kept_summary(&g.runs[0]).is_some());
    assert!(g.kept_summary(&g.runs[1]).is_none(), "no summary: run it");
    // A run folder here decides by itself (it may be a newer attempt).
    std::fs::create_dir_all(g.run_dir(&g.runs[0])).unwrap();
    assert!(g.kept_summary(&g.runs[0]).is_none());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_robots_config_applies_to_its_runs_only_and_is_checked() {
    let root = std::env::temp_dir().join(format!("rlhps-grid-robot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let file = root.join("g.toml");
    let head = "name = \"g\"\nfolder = \"runs/g\"\nsteps = 4096\nrobots = [\"hopper\", \"ant\"]\nconditions = [\"ppo\", \"rlhp-700\"]\nseeds = [1]\n[config]\nagent.ppo.ent_coef = 0.01\nagent.ppo.init_logstd = -0.5\n";
    std::fs::write(
        &file,
        format!(
            "{head}[robot_config.ant]\nagent.ppo.init_logstd = -1.0\nagent.reward = \"learned\"\n"
        ),
    )
    .unwrap();
    let g = Grid::load(&file, &root).unwrap();
    let spec = |name: &str| RunSpec::from_name(name).unwrap();
    let ant_ppo = g.resolved_config(&spec("ant__ppo__s1")).unwrap();
    assert_eq!(
        ant_ppo.agent.ppo.init_logstd, -1.0,
        "the robot's over the grid's"
    );
    assert_eq!(ant_ppo.agent.ppo.ent_coef, 0.01, "the grid's still there");
    assert_eq!(
        ant_ppo.agent.reward,
        rlhps_run::config::RewardSource::True,
        "the condition's over the robot's"
    );
    let ant_rlhp = g.resolved_config(&spec("ant__rlhp-700__s1")).unwrap();
    assert_eq!(ant_rlhp.agent.ppo.init_logstd, -1.0);
    for name in ["hopper__ppo__s1", "hopper__rlhp-700__s1"] {
        let c = g.resolved_config(&spec(name)).unwrap();
        assert_eq!(
            c.agent.ppo.init_logstd, -0.5,
            "{name}: another robot's is not applied"
        );
        assert_eq!(c.agent.ppo.ent_coef, 0.01);
    }
    std::fs::write(&file, format!("{head}[robot_config.antt]\nseed = 2\n")).unwrap();
    let err = format!("{:#}", Grid::load(&file, &root).unwrap_err());
    assert!(err.contains("[robot_config.antt] names no robot"), "{err}");
    assert!(err.contains("ant"), "{err}");
    std::fs::write(
        &file,
        format!("{head}[robot_config.ant]\nagent.ppo.init_logstd = \"gentle\"\n"),
    )
    .unwrap();
    let err = format!("{:#}", Grid::load(&file, &root).unwrap_err());
    assert!(err.contains("on ant"), "{err}");
    assert!(err.contains("init_logstd"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_base_config_is_where_every_run_starts_with_its_robots_tables() {
    let root = std::env::temp_dir().join(format!("rlhps-grid-base-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("configs")).unwrap();
    std::fs::write(
        root.join("configs/main.toml"),
        "[labeler]\nkind = \"oracle\"\n[predictor]\nengine = \"plain\"\nround_every_labels = 25\n\
         [robot.ant]\nagent.ppo.init_logstd = -1.0\npredictor.action_squares = true\n",
    )
    .unwrap();
    let file = root.join("g.toml");
    let head = "name = \"g\"\nfolder = \"runs/g\"\nsteps = 4096\nrobots = [\"hopper\", \"ant\"]\nconditions = [\"ppo\", \"rlhp-700\", \"rlhps-700\"]\nseeds = [1]\n";
    std::fs::write(
        &file,
        format!(
            "{head}base = \"configs/main.toml\"\n[config]\npredictor.round_every_labels = 50\n"
        ),
    )
    .unwrap();
    let g = Grid::load(&file, &root).unwrap();
    assert_eq!(
        g.base.as_deref(),
        Some(root.join("configs/main.toml").as_path())
    );
    let spec = |name: &str| RunSpec::from_name(name).unwrap();
    let paper = RunConfig::default();
    let ant = g.resolved_config(&spec("ant__rlhp-700__s1")).unwrap();
    assert_eq!(ant.agent.ppo.init_logstd, -1.0, "the base's robot table");
    assert!(ant.predictor.action_squares);
    assert_eq!(
        ant.predictor.engine,
        rlhps_run::config::TrainingEngine::Plain
    );
    assert_eq!(
        ant.predictor.round_every_labels, 50,
        "the grid's over the base's"
    );
    assert_eq!(ant.labeler.total_labels, 700, "the condition's over both");
    let hopper = g.resolved_config(&spec("hopper__rlhp-700__s1")).unwrap();
    assert_eq!(
        hopper.agent.ppo.init_logstd, paper.agent.ppo.init_logstd,
        "Ant's table only"
    );
    assert!(!hopper.predictor.action_squares);
    assert_eq!(
        hopper.predictor.engine,
        rlhps_run::config::TrainingEngine::Plain
    );
    let scaled = g.resolved_config(&spec("hopper__rlhps-700__s1")).unwrap();
    assert_eq!(
        scaled.labeler.kind,
        LabelerKind::Scaled,
        "the condition's kind, not the base's"
    );
    let ppo = g.resolved_config(&spec("ant__ppo__s1")).unwrap();
    assert_eq!(ppo.agent.reward, rlhps_run::config::RewardSource::True);
    assert_eq!(ppo.agent.ppo.init_logstd, -1.0);
    // The file a run is started with carries the base too (the runner writes it per robot).
    let written = toml::to_string(&g.run_config(&spec("ant__rlhp-700__s1"))).unwrap();
    let back = RunConfig::parse_for(&written, "written", Some(Robot::Ant)).unwrap();
    assert_eq!(back.agent.ppo.init_logstd, -1.0);
    assert_eq!(back.predictor.round_every_labels, 50);
    // A base that is no run config is refused on load, naming the file and the fix.
    std::fs::write(
        root.join("configs/bad.toml"),
        "[predictor]\nengin = \"plain\"\n",
    )
    .unwrap();
    std::fs::write(&file, format!("{head}base = \"configs/bad.toml\"\n")).unwrap();
    let err = format!("{:#}", Grid::load(&file, &root).unwrap_err());
    assert!(
        err.contains("configs/bad.toml") && err.contains("base"),
        "{err}"
    );
    assert!(err.contains("engin"), "{err}");
    std::fs::write(&file, format!("{head}base = \"configs/none.toml\"\n")).unwrap();
    let err = format!("{:#}", Grid::load(&file, &root).unwrap_err());
    assert!(err.contains("configs/none.toml"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn names_round_trip() {
    let s = RunSpec {
        robot: "hopper".into(),
        condition: "rlhps-1400".into(),
        seed: 3,
    };
    assert_eq!(s.name(), "hopper__rlhps-1400__s3");
    assert_eq!(RunSpec::from_name(&s.name()), Some(s));
    assert_eq!(RunSpec::from_name("hopper__ppo"), None);
    assert_eq!(RunSpec::from_name("hopper__ppo__1"), None);
}

/// `deploy/rlhps run` with no --config runs `deploy/configs/default.toml`;
/// `lever-predictor-cadence`'s binary-answer runs are the measurement of exactly that config on
/// each robot (the parity settings, Swimmer's, Walker2d's and Ant's linear reward models, the
/// plain predictor a round per 25 labels), `main-swimmer-step-fit`'s of Swimmer's since its
/// learned reward reads the step, and the paper preset is the built-in default every
/// other grid starts from.
#[test]
fn the_main_jobs_config_is_what_the_parity_grid_measured() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let grid = |name: &str| {
        let file = format!("deploy/experiments/{name}.toml");
        Grid::load(&root.join(file), &root).unwrap()
    };
    // Swimmer's and Walker2d's linear reward model, and Ant's with the actions' squares, were
    // measured after the parity grid, on its settings.
    // Since session 21 the predictor's cadence (plain engine, a round per 25 labels) on every
    // robot: `lever-predictor-cadence` ran exactly the main job's config.
    let cadence = grid("lever-predictor-cadence");
    let swimmer = grid("main-swimmer-step-fit");
    let main_job = root.join("deploy/configs/default.toml");
    let paper = RunConfig::load(&root.join("deploy/configs/paper.toml")).unwrap();
    assert_eq!(
        paper,
        RunConfig::default(),
        "the paper preset is the built-in default"
    );
    for robot in Robot::ALL {
        let spec = RunSpec {
            robot: robot.name().into(),
            condition: "rlhp-1400".into(),
            seed: 1,
        };
        // Swimmer's learned reward of the step, fitted from the first round, since session 24:
        // `main-swimmer-step-fit` ran exactly the main job's Swimmer config.
        let measured = match robot {
            Robot::Swimmer => &swimmer,
            _ => &cadence,
        };
        assert!(measured.runs.contains(&spec), "{}", spec.name());
        let mut job = RunConfig::load_for(&main_job, Some(robot)).unwrap();
        // What `rlhps-agent init` sets for every pipeline run.
        job.agent.reward = rlhps_run::config::RewardSource::Learned;
        let mut ran = measured.resolved_config(&spec).unwrap();
        if robot == Robot::Swimmer {
            // `main-swimmer-step-fit` ran `min_labels = 350`, the up-front labels, which the
            // pretraining's first round waits for anyway; the main job leaves it at its default
            // (350 stalled every 700-label run). The same first round at 1400 labels.
            assert_eq!(ran.predictor.min_labels, 350);
            assert_eq!(job.first_round_labels(true), ran.first_round_labels(true));
            assert_eq!(job.first_round_labels(true).labels, 350);
            ran.predictor.min_labels = job.predictor.min_labels;
        }
        assert_eq!(job, ran, "{}", robot.name());
        assert_eq!(job.labeler.kind, LabelerKind::Oracle);
        // At either budget the main job's first round waits only for labels asked before the
        // agent waits for its weights (a run that cannot stall).
        for labels in [1400, 700] {
            job.labeler.total_labels = labels;
            let p = &job.predictor;
            let first = job.first_round_labels(p.pretrain_epochs > p.epochs_per_round);
            assert!(!first.stalls(), "{} at {labels}: {first:?}", robot.name());
        }
    }
    // Swimmer at 700 labels: the first round `main-swimmer-step-fit-700` measured (175 labels,
    // which it set by hand).
    let spec = RunSpec {
        robot: "swimmer".into(),
        condition: "rlhp-700".into(),
        seed: 1,
    };
    let ran = grid("main-swimmer-step-fit-700")
        .resolved_config(&spec)
        .unwrap();
    let mut job = RunConfig::load_for(&main_job, Some(Robot::Swimmer)).unwrap();
    job.agent.reward = rlhps_run::config::RewardSource::Learned;
    job.labeler.total_labels = 700;
    assert_eq!(job.first_round_labels(true), ran.first_round_labels(true));
    assert_eq!(job.first_round_labels(true).labels, 175);
    // `parity-main`, the final comparison, runs the main job's file itself (`base`) on fresh
    // seeds: its label runs are the main job, its PPO runs the main job's settings on the true
    // reward, and it has PPO wherever those differ from the paper grid's.
    let parity = grid("parity-main");
    assert_eq!(parity.base.as_deref(), Some(main_job.as_path()));
    for spec in &parity.runs {
        let robot = Robot::ALL
            .into_iter()
            .find(|r| r.name() == spec.robot)
            .unwrap();
        let mut job = RunConfig::load_for(&main_job, Some(robot)).unwrap();
        job.seed = spec.seed;
        match spec.parsed() {
            Condition::Ppo => job.agent.reward = rlhps_run::config::RewardSource::True,
            Condition::Pipeline { labels, kind, .. } => {
                assert_eq!(kind, LabelerKind::Oracle, "{}", spec.name());
                job.agent.reward = rlhps_run::config::RewardSource::Learned;
                job.labeler.total_labels = labels;
            }
            Condition::Frozen => panic!("{}", spec.name()),
        }
        assert_eq!(
            job,
            parity.resolved_config(spec).unwrap(),
            "{}",
            spec.name()
        );
    }
    for robot in Robot::ALL {
        let runs = |c: &str| {
            parity
                .runs
                .iter()
                .filter(|s| s.robot == robot.name() && s.condition == c)
                .count()
        };
        assert!(
            runs("rlhp-1400") >= 3 && runs("rlhp-700") >= 3,
            "{}",
            robot.name()
        );
        let job = RunConfig::load_for(&main_job, Some(robot)).unwrap();
        let ppo_as_paper = job.agent.ppo == paper.agent.ppo && job.env_options == paper.env_options;
        assert_eq!(runs("ppo") == 0, ppo_as_paper, "{}", robot.name());
    }
    let hopper = RunConfig::load_for(&main_job, Some(Robot::Hopper)).unwrap();
    assert!(hopper.predictor.keep_freed_memory && hopper.agent.ppo == paper.agent.ppo);
    let swimmer = RunConfig::load_for(&main_job, Some(Robot::Swimmer)).unwrap();
    assert_eq!(swimmer.agent.ppo.ent_coef, 0.01);
    assert!(!swimmer.predictor.keep_freed_memory);
    assert_eq!(swimmer.agent.reward_obs, rlhps_run::config::RewardObs::Step);
    assert_eq!(
        hopper.agent.reward_obs,
        rlhps_run::config::RewardObs::Before
    );
    let ant = RunConfig::load_for(&main_job, Some(Robot::Ant)).unwrap();
    assert_eq!(ant.agent.ppo.init_logstd, -1.0);
    assert!(ant.predictor.action_squares && !hopper.predictor.action_squares);
    // A linear reward model on Swimmer, Walker2d and Ant; rl-teacher's MLP elsewhere.
    for robot in Robot::ALL {
        let job = RunConfig::load_for(&main_job, Some(robot)).unwrap();
        let linear = matches!(robot, Robot::Swimmer | Robot::Walker2d | Robot::Ant);
        let want = match linear {
            true => rlhps_run::config::RewardActivation::Identity,
            false => rlhps_run::config::RewardActivation::LeakyRelu,
        };
        assert_eq!(job.predictor.activation, want, "{}", robot.name());
    }
}

#[test]
fn the_shipped_grids_load() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let paper = Grid::load(&root.join("deploy/experiments/paper.toml"), &root).unwrap();
    assert_eq!(paper.name, "paper");
    assert_eq!(paper.steps, 1_000_000);
    // 5 robots x 7 conditions x 3 seeds + 2 robots x 4 label conditions x 2 more seeds +
    // Swimmer's 3 conditions x 5 more seeds.
    assert_eq!(paper.runs.len(), 5 * 7 * 3 + 2 * 4 * 2 + 3 * 5);
    assert_eq!(paper.runs[0].seed, 1);
    assert_eq!(paper.runs.last().unwrap().seed, 8);
    assert!(paper.folder.ends_with("runs/paper"));
    let smoke = Grid::load(&root.join("deploy/experiments/smoke.toml"), &root).unwrap();
    assert!(smoke.runs.len() >= 2);
    let teachers = Grid::load(&root.join("deploy/experiments/teachers.toml"), &root).unwrap();
    // 2 robots x 3 seeds x (rlhp and rlhps under 5 presets + rlhps under noisy-slider); the
    // perfect teacher's runs are the paper grid's.
    assert_eq!(teachers.runs.len(), 2 * 3 * (2 * 5 + 1));
    assert_eq!(teachers.steps, 1_000_000);
    let spec = RunSpec::from_name("halfcheetah__rlhps-1400-noisy-slider__s3").unwrap();
    assert!(teachers.runs.contains(&spec));
    assert_eq!(
        teachers.run_config(&spec)["labeler"]["teacher"]["preset"].as_str(),
        Some("noisy-slider")
    );
}

#[test]
fn merges_condition_over_grid_config() {
    let mut base: toml::Table =
        toml::from_str("[agent]\nreward = \"learned\"\n[agent.ppo]\nnum_steps = 1024\n").unwrap();
    merge(&mut base, &Condition::Ppo.config_fields());
    assert_eq!(base["agent"]["reward"].as_str(), Some("true"));
    assert_eq!(base["agent"]["ppo"]["num_steps"].as_integer(), Some(1024));
}

#[test]
fn a_frozen_run_is_the_agent_alone_on_its_robots_saved_reward() {
    let root = std::env::temp_dir().join(format!("rlhps-grid-frozen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let file = root.join("f.toml");
    let grid = |robots: &str, extra: &str| {
        std::fs::write(
            &file,
            format!("name = \"f\"\nfolder = \"runs/f\"\nsteps = 4096\nrobots = [{robots}]\nconditions = [\"frozen\", \"ppo\"]\nseeds = [1]\n{extra}"),
        )
        .unwrap();
        Grid::load(&file, &root)
    };
    // Each robot's own file, a relative path taken from the root (the agent starts elsewhere).
    let g = grid(
        "\"swimmer\", \"hopper\"",
        "[robot_config.swimmer]\nagent.reward_weights = \"frozen/swimmer.safetensors\"\nagent.ppo.ent_coef = 0.01\n[robot_config.hopper]\nagent.reward_weights = \"/abs/hopper.safetensors\"\n",
    )
    .unwrap();
    let run = |robot: &str, condition: &str| {
        g.runs
            .iter()
            .find(|s| s.robot == robot && s.condition == condition)
            .unwrap()
    };
    let c = g.resolved_config(run("swimmer", "frozen")).unwrap();
    assert_eq!(c.agent.reward, rlhps_run::config::RewardSource::Learned);
    assert_eq!(
        c.agent.reward_weights.as_deref(),
        Some(root.join("frozen/swimmer.safetensors").as_path())
    );
    assert_eq!(
        g.resolved_config(run("hopper", "frozen"))
            .unwrap()
            .agent
            .reward_weights,
        Some("/abs/hopper.safetensors".into())
    );
    // PPO beside the frozen runs trains on the true reward, with the same settings otherwise.
    let ppo = g.resolved_config(run("swimmer", "ppo")).unwrap();
    assert_eq!(ppo.agent.reward, rlhps_run::config::RewardSource::True);
    assert_eq!(
        (ppo.agent.reward_weights, ppo.agent.ppo.ent_coef),
        (None, 0.01)
    );
    assert!(run("hopper", "frozen").parsed().agent_alone() && Condition::Ppo.agent_alone());
    assert!(!Condition::parse("rlhp-700").unwrap().agent_alone());
    // A frozen condition without a file is refused when the grid loads, naming where to set it.
    let err = format!("{:#}", grid("\"hopper\"", "").unwrap_err());
    assert!(err.contains("[robot_config.<robot>]"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

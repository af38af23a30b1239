//! The training thread: every stored label comes in over a channel, split once and for all into
//! training and validation by its id; a round of epochs runs whenever new labels came, and the
//! weights go back over a channel to be published.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tracing::{info, warn};

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::{
    Clip, EnsembleTrainer, InputNorm, LabelLoss, LabeledPair, RewardEnsemble,
};

use crate::db::StoredPreference;
use crate::weights::spec;

/// A stored label as training data; with `actions` false its clips' actions are zeroed (the
/// reward model of observations only, `predictor.reward_actions`).
pub fn to_pair(p: &StoredPreference, actions: bool) -> anyhow::Result<LabeledPair> {
    let (len, o, a) = (p.len as usize, p.obs_dim as usize, p.act_dim as usize);
    let act = |v: &Vec<f32>| {
        if actions {
            v.clone()
        } else {
            vec![0.0; v.len()]
        }
    };
    let left = Clip::new(p.left_obs.clone(), act(&p.left_act), len, o, a)?;
    let right = Clip::new(p.right_obs.clone(), act(&p.right_act), len, o, a)?;
    Ok(LabeledPair::new(left, right, p.z)?)
}

fn is_validation(label_id: u64, val_fraction: f64) -> bool {
    // SplitMix64 of the id: a fixed, uniform split that survives restarts.
    let mut z = label_id.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z % 10_000) < (val_fraction * 10_000.0) as u64
}

/// Weights ready to publish.
pub struct Trained {
    /// Flat parameters.
    pub flat: Vec<f32>,
    /// Labels trained on.
    pub labels: u64,
    /// Held-out accuracy (NaN: no validation labels yet).
    pub val_accuracy: f32,
}

/// What the training thread starts from and the channels it talks over.
pub struct Training {
    /// The run's config.
    pub config: RunConfig,
    /// The latest saved weights to go on from (none: a fresh ensemble of the run's seed).
    pub start: Option<Vec<f32>>,
    /// Every stored label, with its id.
    pub labels: mpsc::Receiver<(u64, LabeledPair)>,
    /// Where trained weights go.
    pub weights: mpsc::Sender<Trained>,
}

impl Training {
    /// Gathers labels, trains a round whenever new ones came and sends the weights, until `stop`
    /// (after a last round on the labels no round has trained on yet) or until the label channel
    /// closes.
    pub fn run(self, stop: &AtomicBool) -> anyhow::Result<()> {
        let Self {
            config,
            start,
            labels: labels_rx,
            weights: weights_tx,
        } = self;
        let p = &config.predictor;
        let spec = spec(&config);
        let loss = LabelLoss::from(p);
        // With input normalisation the trainer's parameters are on standardised inputs under
        // `norm`; a restart's saved (raw, published) weights start under the identity, a fresh
        // ensemble's initialisation under the first fit (so it is drawn on standardised inputs).
        let mut norm = (p.normalize_inputs && start.is_some()).then(|| InputNorm::identity(&spec));
        // A fresh ensemble with `pretrain_epochs` waits for the schedule's up-front labels (or
        // `min_labels`, if more) and trains that long on them first; a restart goes on from its
        // saved weights with ordinary rounds.
        let pretraining = start.is_none() && p.pretrain_epochs > p.epochs_per_round;
        let mut pretrain = pretraining.then_some(p.pretrain_epochs);
        let first = config.first_round_labels(pretraining);
        if first.stalls() {
            warn!(
                first_round_labels = first.labels,
                asked = first.asked,
                agent_step = first.agent_step,
                "the first round waits for more labels than the labeler asks for before the agent stops at \
                 agent_step to wait for its first weights: no weights will come and the run will not move; lower \
                 predictor.min_labels (with pretrain_epochs the up-front labels count too) to at most `asked`"
            );
        }
        let first_labels = first.labels;
        let mut trainer = match start {
            Some(flat) => EnsembleTrainer::with_ensemble(
                RewardEnsemble::from_flat(spec.clone(), &flat)?,
                p.learning_rate,
                loss,
            )?,
            None => EnsembleTrainer::new(spec.clone(), config.seed, p.learning_rate, loss)?,
        };
        trainer.set_weight_decay(p.weight_decay)?;
        trainer.set_engine(p.engine);
        info!(
            engine = ?p.engine,
            activation = ?p.activation,
            action_squares = p.action_squares,
            loss = ?loss,
            normalize_inputs = p.normalize_inputs,
            round_interval_secs = p.round_interval_secs,
            round_duty = p.round_duty,
            round_every_labels = p.round_every_labels,
            "reward trainer ready"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7072_6564);
        let (mut train, mut val): (Vec<LabeledPair>, Vec<LabeledPair>) = (Vec::new(), Vec::new());
        let interval = Duration::from_secs_f64(p.round_interval_secs);
        // Labels not trained on yet, when the last round started, and how long it took.
        let mut untrained = 0u64;
        let mut last_round: Option<(Instant, Duration)> = None;
        let keep = |id: u64, pair, train: &mut Vec<LabeledPair>, val: &mut Vec<LabeledPair>| {
            if is_validation(id, p.val_fraction) {
                val.push(pair)
            } else {
                train.push(pair)
            }
        };
        loop {
            // Told to stop (or the service closed the channel): every label still on its way is
            // taken (the service closes the channel once its loop has ended, so nothing comes
            // after), then one last round trains on whatever the rounds so far have not, so that
            // the saved reward model holds every stored label, interval or not.
            let mut stopping = stop.load(Ordering::Relaxed);
            if stopping {
                for (id, pair) in labels_rx.iter() {
                    untrained += 1;
                    keep(id, pair, &mut train, &mut val);
                }
            } else {
                match labels_rx.recv_timeout(Duration::from_millis(100)) {
                    Ok((id, pair)) => {
                        untrained += 1;
                        keep(id, pair, &mut train, &mut val);
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) if untrained > 0 => {}
                    Err(mpsc::RecvTimeoutError::Timeout) => continue,
                    // Closed while this thread waited: the stop came after the check above.
                    Err(mpsc::RecvTimeoutError::Disconnected) => stopping = true,
                }
                while let Ok((id, pair)) = labels_rx.try_recv() {
                    untrained += 1;
                    keep(id, pair, &mut train, &mut val);
                }
            }
            let total = (train.len() + val.len()) as u64;
            let needed = if last_round.is_none() {
                first_labels
            } else {
                p.min_labels
            };
            // After the first round, a round waits for `round_every_labels` new ones (a stop
            // trains on whatever is left).
            let new_needed = if last_round.is_none() || stopping {
                1
            } else {
                p.round_every_labels.max(1)
            };
            if total < needed || train.is_empty() || untrained < new_needed {
                if stopping {
                    break;
                }
                continue;
            }
            if !stopping
                && last_round.is_some_and(|(t, took)| {
                    t.elapsed() < next_round_after(took, interval, p.round_duty)
                })
            {
                continue;
            }
            untrained = 0;
            let started = Instant::now();
            let epochs = pretrain.take().unwrap_or(p.epochs_per_round);
            last_round = Some((started, Duration::ZERO));
            let normed = if p.normalize_inputs {
                let fitted = InputNorm::fit(&spec, &train);
                if let Some(old) = &norm {
                    let flat = old.reexpress(&fitted, &spec, &trainer.to_flat()?)?;
                    trainer.set_flat(&flat)?;
                }
                let normed: Vec<LabeledPair> =
                    train.iter().map(|x| fitted.pair(&spec, x)).collect();
                norm = Some(fitted);
                Some(normed)
            } else {
                None
            };
            let train_set = match &normed {
                Some(t) => t,
                None => &train,
            };
            let refs: Vec<&LabeledPair> = train_set.iter().collect();
            let mut loss_value = f64::NAN;
            for _ in 0..epochs {
                loss_value = trainer.train_epoch(&refs, p.batch_size, &mut rng)?;
            }
            let mut flat = match &norm {
                Some(n) => n.fold(&spec, &trainer.to_flat()?)?,
                None => trainer.to_flat()?,
            };
            if !p.reward_actions {
                // Trained on zero actions, so these weights never learned anything; zeroed, the
                // published net ignores whatever actions its readers give it.
                spec.zero_action_weights(&mut flat);
            }
            let val_refs: Vec<&LabeledPair> = val.iter().collect();
            let acc = if val_refs.is_empty() {
                f64::NAN
            } else if p.normalize_inputs {
                // The published (folded) net on the raw clips: what the agent will compute.
                let published = RewardEnsemble::from_flat(spec.clone(), &flat)?;
                EnsembleTrainer::with_ensemble(published, p.learning_rate, loss)?
                    .accuracy(&val_refs)?
            } else {
                trainer.accuracy(&val_refs)?
            };
            if let Some((_, took)) = last_round.as_mut() {
                *took = started.elapsed();
            }
            info!(
                labels = total,
                train = train.len(),
                epochs,
                val = val.len(),
                loss = format!("{loss_value:.4}"),
                val_accuracy = format!("{acc:.3}"),
                trusted = trainer
                    .trusted_share()
                    .map_or_else(|| "all".to_string(), |t| format!("{t:.3}")),
                secs = format!("{:.2}", started.elapsed().as_secs_f64()),
                "{}",
                if stopping {
                    "trained a last round before stopping"
                } else {
                    "trained a round"
                }
            );
            if weights_tx
                .send(Trained {
                    flat,
                    labels: total,
                    val_accuracy: acc as f32,
                })
                .is_err()
                || stopping
            {
                break;
            }
        }
        Ok(())
    }
}

/// The least time from one round's start to the next's: the interval, or the round's own length
/// `took` over the duty (the share of wall time training may take), whichever is longer.
fn next_round_after(took: Duration, interval: Duration, duty: f64) -> Duration {
    let by_duty = if duty > 0.0 && duty < 1.0 {
        Duration::try_from_secs_f64(took.as_secs_f64() / duty).unwrap_or(Duration::MAX)
    } else {
        took
    };
    interval.max(by_duty)
}

#[cfg(test)]
mod tests {
    use super::next_round_after;
    use std::time::Duration;

    #[test]
    fn a_duty_spaces_rounds_by_their_own_length_and_an_interval_is_a_floor() {
        let ms = Duration::from_millis;
        // Back to back: the next round may start as soon as this one ended.
        assert_eq!(next_round_after(ms(300), Duration::ZERO, 1.0), ms(300));
        // A quarter of the time: a 300 ms round is followed by 900 ms without one.
        assert_eq!(next_round_after(ms(300), Duration::ZERO, 0.25), ms(1200));
        // The interval holds where it is the longer, the duty where it is.
        assert_eq!(next_round_after(ms(300), ms(5000), 0.25), ms(5000));
        assert_eq!(next_round_after(ms(2000), ms(5000), 0.25), ms(8000));
        assert_eq!(next_round_after(ms(2000), ms(5000), 1.0), ms(5000));
    }
}

//! How many preference labels should have been requested by a given agent timestep.
//!
//! A share of the label budget is available before training (Christiano et al. and
//! rl-teacher ask 25 % up front; the paper says a share of the labels is collected at the
//! start), and the rest is spread over the run at a rate that decays exponentially, from
//! `r0` at step 0 to `0.01 r0` at the last step, like rl-teacher's `LabelAnnealer`
//! (`0.01 ** (t / T)`).
//!
//! With `x = t / T`, `initial = round(total_labels * initial_fraction)` and
//! `remaining = total_labels - initial`:
//!
//! ```text
//! wanted_by(t) = initial + floor(remaining * (1 - 0.01^x) / (1 - 0.01))   for t < T
//! wanted_by(t) = total_labels                                            for t >= T
//! ```
//!
//! The rate `d/dt` of the bracket is `ln(100) / (0.99 T) * 0.01^x`, decaying by 100x over
//! the run. rl-teacher uses the same curve without the `/ (1 - 0.01)` normalisation, so it
//! ends at `initial + 0.99 remaining`; we normalise so the whole budget is used by `T`.
//! [`LabelSchedule::step_for`] finds the exact first step by bisection on `wanted_by`, so that it
//! agrees with the integer rounding of `wanted_by` exactly.
//!
//! # Curves
//! The share of `remaining` due by `x = t / T` ([`ScheduleCurve`]):
//!
//! ```text
//! exponential (default):  (1 - 0.01^x) / (1 - 0.01)            rate falls 100x over the run
//! hyperbolic, scale c:    ln(1 + t / c) / ln(1 + T / c)         rate proportional to c / (t + c)
//! ```
//!
//! `hyperbolic` is the rate Christiano et al. 2017 state ("proportional to 2e6 / (T + 2e6)", so
//! `c = 2e6` steps): over a 1M-step run the rate falls only to 2/3 of its start, and the labels
//! keep following the policy to the end, where `exponential` has asked 90 % of them by 40 % of
//! the steps.

use serde::{Deserialize, Serialize};
use std::fmt;

/// Ratio of the label rate at the last timestep to the rate at step 0 (as in rl-teacher).
pub const DECAY_FLOOR: f64 = 0.01;

/// How the labels after the initial share are spread over the run (module docs: the formulas).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScheduleCurve {
    /// rl-teacher's `LabelAnnealer`: the rate decays as `0.01^(t / T)` (the paper's runs).
    #[default]
    Exponential,
    /// Christiano et al. 2017's stated rate, proportional to `scale / (t + scale)`.
    Hyperbolic,
}

/// The default `hyperbolic` scale: Christiano et al.'s 2e6 steps.
pub const DEFAULT_HYPERBOLIC_SCALE: f64 = 2e6;

/// Why a [`LabelSchedule`] is invalid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScheduleError {
    /// `total_timesteps` is 0.
    ZeroTimesteps,
    /// `initial_fraction` is outside `[0, 1]` or NaN.
    FractionOutOfRange(f64),
    /// The hyperbolic scale is not a positive finite number of steps.
    ScaleOutOfRange(f64),
}

impl fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroTimesteps => write!(f, "label schedule needs total_timesteps > 0"),
            Self::FractionOutOfRange(v) => {
                write!(
                    f,
                    "label schedule initial_fraction must be in [0, 1], got {v}"
                )
            }
            Self::ScaleOutOfRange(v) => write!(
                f,
                "label schedule scale must be a positive number of steps (Christiano: 2e6), got {v}"
            ),
        }
    }
}

impl std::error::Error for ScheduleError {}

/// The label budget over a training run (see the module docs for the curve).
///
/// Build it with [`LabelSchedule::new`], which validates. A value built or deserialised
/// directly may be invalid; [`LabelSchedule::validate`] checks it, and the methods stay
/// total for invalid values: `initial_fraction` is clamped to `[0, 1]` (NaN counts as 0)
/// and `total_timesteps == 0` makes the whole budget due at step 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelSchedule {
    /// Total number of labels over the run.
    pub total_labels: u64,
    /// Share of `total_labels` requested before training, in `[0, 1]`.
    pub initial_fraction: f64,
    /// Agent timesteps of the whole run (> 0); the whole budget is due by then.
    pub total_timesteps: u64,
    /// How the rest of the budget is spread (default: exponential).
    #[serde(default)]
    pub curve: ScheduleCurve,
    /// `curve = hyperbolic`: the scale `c` in steps (> 0; unused otherwise).
    #[serde(default = "default_scale")]
    pub scale: f64,
}

fn default_scale() -> f64 {
    DEFAULT_HYPERBOLIC_SCALE
}

impl LabelSchedule {
    /// A validated exponential schedule: `total_timesteps > 0` and `initial_fraction` in `[0, 1]`.
    pub fn new(
        total_labels: u64,
        initial_fraction: f64,
        total_timesteps: u64,
    ) -> Result<Self, ScheduleError> {
        let s = Self {
            total_labels,
            initial_fraction,
            total_timesteps,
            curve: ScheduleCurve::Exponential,
            scale: DEFAULT_HYPERBOLIC_SCALE,
        };
        s.validate()?;
        Ok(s)
    }

    /// The same budget spread by `curve` (with `scale` steps for `hyperbolic`), validated.
    pub fn with_curve(mut self, curve: ScheduleCurve, scale: f64) -> Result<Self, ScheduleError> {
        self.curve = curve;
        self.scale = scale;
        self.validate()?;
        Ok(self)
    }

    /// Check the invariants that [`LabelSchedule::new`] enforces.
    pub fn validate(&self) -> Result<(), ScheduleError> {
        if self.total_timesteps == 0 {
            return Err(ScheduleError::ZeroTimesteps);
        }
        if !(0.0..=1.0).contains(&self.initial_fraction) {
            return Err(ScheduleError::FractionOutOfRange(self.initial_fraction));
        }
        if self.curve == ScheduleCurve::Hyperbolic && !(self.scale > 0.0 && self.scale.is_finite())
        {
            return Err(ScheduleError::ScaleOutOfRange(self.scale));
        }
        Ok(())
    }

    /// Labels available at step 0: `round(total_labels * initial_fraction)` (half away from
    /// zero), never above `total_labels`.
    pub fn initial_labels(&self) -> u64 {
        let f = if self.initial_fraction.is_nan() {
            0.0
        } else {
            self.initial_fraction.clamp(0.0, 1.0)
        };
        // Float -> int `as` saturates; the result is within [0, total] up to rounding.
        ((self.total_labels as f64 * f).round() as u64).min(self.total_labels)
    }

    /// Labels that should have been requested by agent timestep `agent_step`: monotone
    /// non-decreasing in `agent_step`, `initial_labels()` at step 0, `total_labels` for
    /// `agent_step >= total_timesteps`, never above `total_labels`.
    pub fn wanted_by(&self, agent_step: u64) -> u64 {
        if agent_step >= self.total_timesteps {
            return self.total_labels;
        }
        let initial = self.initial_labels();
        let remaining = self.total_labels - initial;
        let share = self.share(agent_step);
        let spread = (remaining as f64 * share.clamp(0.0, 1.0)).floor() as u64;
        initial.saturating_add(spread.min(remaining))
    }

    /// The share of the labels after the initial ones due by `agent_step < total_timesteps`
    /// (module docs: the curves); NaN for an invalid scale, which `wanted_by` clamps to 0.
    fn share(&self, agent_step: u64) -> f64 {
        let (t, total) = (agent_step as f64, self.total_timesteps as f64);
        match self.curve {
            ScheduleCurve::Exponential => (1.0 - DECAY_FLOOR.powf(t / total)) / (1.0 - DECAY_FLOOR),
            ScheduleCurve::Hyperbolic => (t / self.scale).ln_1p() / (total / self.scale).ln_1p(),
        }
    }

    /// Labels still due at `agent_step` given `labels_so_far` already requested:
    /// `wanted_by(agent_step) - labels_so_far`, or 0 if that is negative.
    pub fn due(&self, agent_step: u64, labels_so_far: u64) -> u64 {
        self.wanted_by(agent_step).saturating_sub(labels_so_far)
    }

    /// The first agent step `t` with `wanted_by(t) >= labels`, or `None` if
    /// `labels > total_labels`. Bisection over `[0, total_timesteps]`: at most ~64
    /// evaluations of [`LabelSchedule::wanted_by`].
    pub fn step_for(&self, labels: u64) -> Option<u64> {
        if labels > self.total_labels {
            return None;
        }
        if self.wanted_by(0) >= labels {
            return Some(0);
        }
        // Invariant: wanted_by(lo) < labels <= wanted_by(hi); wanted_by(T) = total.
        let (mut lo, mut hi) = (0_u64, self.total_timesteps);
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if self.wanted_by(mid) >= labels {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_like() -> LabelSchedule {
        LabelSchedule::new(1000, 0.25, 1000).unwrap_or(LabelSchedule {
            total_labels: 0,
            initial_fraction: 0.0,
            total_timesteps: 1,
            curve: ScheduleCurve::Exponential,
            scale: DEFAULT_HYPERBOLIC_SCALE,
        })
    }

    #[test]
    fn hand_computed_points() {
        let s = paper_like();
        // initial = round(250) = 250, remaining = 750.
        assert_eq!(s.initial_labels(), 250);
        assert_eq!(s.wanted_by(0), 250);
        // t = 250: 0.01^0.25 = 0.316228 -> (1 - 0.316228)/0.99 = 0.690679 -> 750 * that =
        // 518.009 -> 518 -> 768.
        assert_eq!(s.wanted_by(250), 768);
        // t = 500: 0.01^0.5 = 0.1 -> 0.9/0.99 = 0.909091 -> 681.8 -> 681 -> 931.
        // (rl-teacher: 250 + 750 * 0.9 = 925.)
        assert_eq!(s.wanted_by(500), 931);
        // t = 999: 0.01^0.999 = 0.0100462 -> 0.999953 -> 749.96 -> 749 -> 999.
        assert_eq!(s.wanted_by(999), 999);
        assert_eq!(s.wanted_by(1000), 1000);
        assert_eq!(s.wanted_by(u64::MAX), 1000);
    }

    #[test]
    fn monotone_and_bounded() {
        for s in [
            paper_like(),
            LabelSchedule::new(1400, 0.25, 2_000_000).unwrap_or(paper_like()),
            LabelSchedule::new(7, 0.1, 13).unwrap_or(paper_like()),
            LabelSchedule::new(700, 0.0, 1).unwrap_or(paper_like()),
            paper_like()
                .with_curve(ScheduleCurve::Hyperbolic, 2e6)
                .unwrap_or(paper_like()),
            LabelSchedule::new(7, 0.1, 13)
                .and_then(|s| s.with_curve(ScheduleCurve::Hyperbolic, 1.0))
                .unwrap_or(paper_like()),
        ] {
            let step = (s.total_timesteps / 5000).max(1);
            let mut prev = s.wanted_by(0);
            let mut t = 0;
            while t <= s.total_timesteps + step {
                let w = s.wanted_by(t);
                assert!(w >= prev, "{s:?}: wanted_by({t}) = {w} < {prev}");
                assert!(w <= s.total_labels);
                prev = w;
                t += step;
            }
            assert_eq!(s.wanted_by(s.total_timesteps), s.total_labels);
        }
    }

    #[test]
    fn rate_decays() {
        // Labels added over the first tenth of the run exceed those over the last tenth
        // by about 100^0.9 ~ 63x: first = 750 * (1 - 0.01^0.1) / 0.99 = 279.58 -> 529 - 250,
        // last = 750 * (0.01^0.9 - 0.01) / 0.99 = 4.43; floors: 1000 - (250 + 745) = 5.
        let s = paper_like();
        let first = s.wanted_by(100) - s.wanted_by(0);
        let last = s.wanted_by(1000) - s.wanted_by(900);
        assert_eq!(first, 279);
        assert_eq!(last, 5);
    }

    #[test]
    fn hyperbolic_hand_computed_points() {
        // 1000 labels, 250 up front, T = 1000, c = 1000: share(t) = ln(1 + t/1000) / ln 2.
        let s = paper_like()
            .with_curve(ScheduleCurve::Hyperbolic, 1000.0)
            .unwrap_or(paper_like());
        assert_eq!(s.curve, ScheduleCurve::Hyperbolic);
        assert_eq!(s.wanted_by(0), 250);
        // t = 250: ln 1.25 / ln 2 = 0.321928 -> 750 * that = 241.45 -> 241 -> 491.
        assert_eq!(s.wanted_by(250), 491);
        // t = 500: ln 1.5 / ln 2 = 0.584963 -> 438.72 -> 438 -> 688 (exponential: 931).
        assert_eq!(s.wanted_by(500), 688);
        assert_eq!(s.wanted_by(1000), 1000);
        // The rate halves over the run (c / (t + c) from 1 to 1/2): first tenth ln 1.1 / ln 2
        // = 0.137504 -> 103; last tenth 1000 - (250 + floor(750 ln 1.9 / ln 2 = 694.5)) = 56.
        assert_eq!(s.wanted_by(100) - s.wanted_by(0), 103);
        assert_eq!(s.wanted_by(1000) - s.wanted_by(900), 56);
        // Christiano's c = 2e6 over 1M steps: 45 % of the rest by 40 % of the steps
        // (ln 1.2 / ln 1.5 = 0.449660: 1050 * that = 472.1 -> 350 + 472 = 822), against 90 %
        // with the exponential curve.
        let c = LabelSchedule::new(1400, 0.25, 1_000_000)
            .and_then(|s| s.with_curve(ScheduleCurve::Hyperbolic, DEFAULT_HYPERBOLIC_SCALE))
            .unwrap_or(paper_like());
        assert_eq!(c.wanted_by(400_000), 822);
        // Bisection agrees with the curve.
        assert_eq!(c.step_for(822).map(|t| c.wanted_by(t) >= 822), Some(true));
        assert_eq!(
            c.step_for(822).map(|t| c.wanted_by(t - 1) < 822),
            Some(true)
        );
    }

    #[test]
    fn hyperbolic_scale_is_validated() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = paper_like().with_curve(ScheduleCurve::Hyperbolic, bad);
            assert!(
                matches!(e, Err(ScheduleError::ScaleOutOfRange(_))),
                "{bad}: {e:?}"
            );
        }
        // The exponential curve ignores the scale.
        assert!(
            paper_like()
                .with_curve(ScheduleCurve::Exponential, 0.0)
                .is_ok()
        );
        let msg = ScheduleError::ScaleOutOfRange(0.0).to_string();
        assert!(msg.contains("2e6"), "{msg}");
    }

    #[test]
    fn fraction_extremes() {
        // All up front.
        let s = LabelSchedule::new(500, 1.0, 100).unwrap_or(paper_like());
        assert_eq!(s.wanted_by(0), 500);
        assert_eq!(s.wanted_by(50), 500);
        // None up front: 0 at step 0, everything by the end.
        let s = LabelSchedule::new(500, 0.0, 100).unwrap_or(paper_like());
        assert_eq!(s.wanted_by(0), 0);
        assert_eq!(s.wanted_by(100), 500);
        // Rounding of the initial share: 10 * 0.25 = 2.5 -> 3 (half away from zero).
        let s = LabelSchedule::new(10, 0.25, 100).unwrap_or(paper_like());
        assert_eq!(s.initial_labels(), 3);
        // Zero budget.
        let s = LabelSchedule::new(0, 0.25, 100).unwrap_or(paper_like());
        assert_eq!(s.wanted_by(50), 0);
    }

    #[test]
    fn validation() {
        assert_eq!(
            LabelSchedule::new(10, 0.25, 0),
            Err(ScheduleError::ZeroTimesteps)
        );
        assert_eq!(
            LabelSchedule::new(10, 1.5, 10),
            Err(ScheduleError::FractionOutOfRange(1.5))
        );
        assert!(LabelSchedule::new(10, -0.1, 10).is_err());
        assert!(LabelSchedule::new(10, f64::NAN, 10).is_err());
        assert!(LabelSchedule::new(10, 0.0, 1).is_ok());
        let msg = ScheduleError::ZeroTimesteps.to_string();
        assert!(msg.contains("total_timesteps"), "{msg}");
    }

    #[test]
    fn invalid_values_stay_total() {
        // Built directly, bypassing `new`.
        let s = LabelSchedule {
            total_labels: 100,
            initial_fraction: f64::NAN,
            total_timesteps: 0,
            curve: ScheduleCurve::Exponential,
            scale: DEFAULT_HYPERBOLIC_SCALE,
        };
        assert!(s.validate().is_err());
        assert_eq!(s.initial_labels(), 0);
        assert_eq!(s.wanted_by(0), 100);
        let s = LabelSchedule {
            total_labels: 100,
            initial_fraction: 3.0,
            total_timesteps: 10,
            curve: ScheduleCurve::Hyperbolic,
            scale: f64::NAN,
        };
        assert_eq!(s.wanted_by(0), 100);
    }

    #[test]
    fn step_for_inverts_wanted_by() {
        let s = paper_like();
        assert_eq!(s.step_for(0), Some(0));
        assert_eq!(s.step_for(250), Some(0));
        assert_eq!(s.step_for(1001), None);
        for k in 251..=1000 {
            let t = s.step_for(k).unwrap_or(u64::MAX);
            assert!(s.wanted_by(t) >= k, "k = {k}, t = {t}");
            assert!(t == 0 || s.wanted_by(t - 1) < k, "k = {k}, t = {t}");
        }
        // 931 first reached at 500 or earlier; 768 at 250 or earlier.
        assert!(s.step_for(931).is_some_and(|t| t <= 500));
        assert!(s.step_for(768).is_some_and(|t| t <= 250));
    }

    #[test]
    fn due_saturates() {
        let s = paper_like();
        assert_eq!(s.due(0, 0), 250);
        assert_eq!(s.due(0, 240), 10);
        assert_eq!(s.due(0, 300), 0);
    }

    #[test]
    fn serde_roundtrip() {
        let s = paper_like();
        let json = serde_json::to_string(&s).unwrap_or_default();
        assert_eq!(
            json,
            r#"{"total_labels":1000,"initial_fraction":0.25,"total_timesteps":1000,"curve":"exponential","scale":2000000.0}"#
        );
        let back: Result<LabelSchedule, _> = serde_json::from_str(&json);
        assert!(back.is_ok_and(|b| b == s));
        // Written before the curves existed: the exponential curve.
        let old: Result<LabelSchedule, _> = serde_json::from_str(
            r#"{"total_labels":1000,"initial_fraction":0.25,"total_timesteps":1000}"#,
        );
        assert!(old.is_ok_and(|b| b == s));
        let h = s.with_curve(ScheduleCurve::Hyperbolic, 10.0);
        let json = h.map(|h| serde_json::to_string(&h).unwrap_or_default());
        assert!(json.is_ok_and(|j| j.contains(r#""curve":"hyperbolic","scale":10.0"#)));
    }
}

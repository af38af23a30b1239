//! glibc's allocator, told to keep what candle frees.
//!
//! candle allocates every op's result afresh (a Hopper minibatch's hidden layer is 64 pairs x 2
//! clips x 50 steps x 64 units = 1.6 MB) and frees it a moment later. With glibc's defaults such
//! blocks are either `mmap`ed and unmapped each time or, once the dynamic threshold has risen,
//! carved from the training thread's arena and given back to the kernel when the arena's top is
//! trimmed; either way every new tensor is fresh zeroed pages, faulted in one by one. Measured
//! (`docs/RESULTS.md`, issue 18): a Hopper RLHPS run's candle predictor spent 15.1 s of its 26.9 s
//! of CPU in the kernel, and a training round at 1,390 labels took 7.7 s; with the two thresholds
//! below 0.2-0.35 s in the kernel and 2.9 s a round. The arithmetic is the same, bit for bit.
//!
//! Opt-in: `predictor.keep_freed_memory = true` in the run's config, or
//! `RLHPS_PREDICTOR_MALLOC=keep` in the predictor's environment, sets the thresholds; without
//! either glibc's defaults stay. Not the default because rounds back to back then come 2.6x
//! as often, and on the `lever-predictor-malloc` grid that cadence left Algorithm 1's answers
//! (RLHPS, the default kind) behind, P(better) 0.33 over 6 runs (`docs/RESULTS.md`): the spaced configurations
//! (`round_interval_secs`) are where it saves CPU without changing what is learned.

/// [`keep_freed_memory`] when the run's config asks for it (`predictor.keep_freed_memory`) and
/// [`from_env`] has not already set the thresholds; otherwise what `from_env` did. Call it once
/// the config is read, before training starts.
pub fn for_config(keep: bool, from_env: MallocTuning) -> MallocTuning {
    if keep && from_env != MallocTuning::Set {
        keep_freed_memory()
    } else {
        from_env
    }
}

/// The environment variable that sets the thresholds when it is `keep`.
pub const MALLOC_ENV: &str = "RLHPS_PREDICTOR_MALLOC";

/// What [`from_env`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MallocTuning {
    /// Both thresholds set.
    Set,
    /// glibc's defaults kept ([`MALLOC_ENV`] is not `keep`).
    GlibcDefaults,
    /// Not glibc (or glibc refused a value): nothing to set.
    Unavailable,
}

/// [`keep_freed_memory`] when [`MALLOC_ENV`] is `keep`, else nothing. Call it first thing in
/// `main`.
pub fn from_env() -> MallocTuning {
    if std::env::var(MALLOC_ENV).is_ok_and(|v| v == "keep") {
        keep_freed_memory()
    } else {
        MallocTuning::GlibcDefaults
    }
}

/// Blocks up to this size come from the arena instead of their own mapping (glibc's largest
/// accepted value on 64-bit targets, 32 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 32 << 20;
/// Free memory at an arena's top is kept up to this much before it goes back to the kernel
/// (1 GiB: the predictor's working set is tens of MB, so in practice never).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: libc::c_int = 1 << 30;

/// Sets glibc's mmap and trim thresholds so that memory freed by one training step is reused by
/// the next instead of returned to the kernel. Process-wide.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn keep_freed_memory() -> MallocTuning {
    // SAFETY: mallopt only changes the allocator's parameters; glibc takes its own lock.
    let ok = unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
    };
    if ok {
        MallocTuning::Set
    } else {
        MallocTuning::Unavailable
    }
}

/// Not glibc: nothing to set.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn keep_freed_memory() -> MallocTuning {
    MallocTuning::Unavailable
}

#[cfg(all(test, target_os = "linux", target_env = "gnu"))]
mod tests {
    use super::*;

    /// Linux's `RUSAGE_THREAD` (the libc crate defines it for other targets only).
    const RUSAGE_THREAD: libc::c_int = 1;

    fn minor_faults_of_this_thread() -> i64 {
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: getrusage writes into the struct we own.
        let rc = unsafe { libc::getrusage(RUSAGE_THREAD, &mut usage) };
        assert_eq!(rc, 0, "getrusage failed");
        usage.ru_minflt
    }

    /// The config's switch sets the thresholds unless the environment already did, and leaves
    /// glibc's defaults when it is off.
    #[test]
    fn the_config_switch_sets_the_thresholds_once_and_only_when_asked() {
        use MallocTuning::*;
        assert_eq!(for_config(false, GlibcDefaults), GlibcDefaults);
        assert_eq!(for_config(false, Set), Set);
        assert_eq!(for_config(true, Set), Set);
        assert_eq!(for_config(true, GlibcDefaults), Set);
    }

    /// candle's pattern, in miniature: a training step keeps its graph's tensors alive until
    /// the backward pass (here 16 of 2 MiB each, written in full), then frees them all, 20
    /// steps in a row. With the thresholds set only the first step faults its pages in (8,192
    /// pages of 4 KiB); with glibc's defaults the freed 32 MiB go back to the kernel and every
    /// step faults them in again (checked by running this test without the call: 163,000).
    #[test]
    fn freed_tensors_are_reused_without_faulting_their_pages_in_again() {
        assert_eq!(keep_freed_memory(), MallocTuning::Set);
        const FLOATS: usize = 1 << 19; // 2 MiB of f32
        const TENSORS: usize = 16;
        const STEPS: usize = 20;
        let faults = std::thread::spawn(|| {
            let before = minor_faults_of_this_thread();
            let mut checksum = 0f32;
            for step in 0..STEPS {
                let graph: Vec<Vec<f32>> = (0..TENSORS)
                    .map(|i| (0..FLOATS).map(|k| (k + i + step) as f32).collect())
                    .collect();
                checksum += std::hint::black_box(&graph)[TENSORS / 2][FLOATS / 2];
            }
            assert!(checksum > 0.0);
            minor_faults_of_this_thread() - before
        })
        .join()
        .expect("the allocating thread panicked");
        let pages_per_step = (TENSORS * FLOATS * 4 / 4096) as i64;
        assert!(
            faults < 3 * pages_per_step,
            "{faults} minor page faults over {STEPS} steps of {pages_per_step} pages each: \
             freed memory went back to the kernel"
        );
    }
}

//! Figures of a video run: latency percentiles, and how the CPU time splits between the nets and
//! GStreamer (the decode share).

use std::time::Duration;

/// Latencies of every frame, milliseconds, for percentiles over the run or its last stretch.
#[derive(Clone, Debug, Default)]
pub struct LatencyStats {
    all: Vec<f32>,
    scratch: Vec<f32>,
}

impl LatencyStats {
    /// Room for `n` frames before the first growth.
    pub fn with_capacity(n: usize) -> LatencyStats {
        LatencyStats { all: Vec::with_capacity(n), scratch: Vec::with_capacity(n) }
    }

    /// One frame's latency.
    pub fn push(&mut self, ms: f32) {
        self.all.push(ms);
    }

    /// Frames recorded.
    pub fn len(&self) -> usize {
        self.all.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.all.is_empty()
    }

    /// The `p`-th percentiles (0..=100, nearest rank) of the frames from the `from`-th on.
    pub fn percentiles<const N: usize>(&mut self, from: usize, p: [f64; N]) -> Option<[f32; N]> {
        let part = self.all.get(from..).filter(|s| !s.is_empty())?;
        self.scratch.clear();
        self.scratch.extend_from_slice(part);
        self.scratch.sort_by(f32::total_cmp);
        let n = self.scratch.len();
        Some(p.map(|p| {
            let rank = ((p / 100.0 * n as f64).ceil() as usize).clamp(1, n);
            self.scratch[rank - 1]
        }))
    }
}

/// CPU time of this process's threads, split: the caller's side (the main thread and threads
/// named `safeuav*`, the CPU engine's workers) and everything else (GStreamer's threads: demux,
/// decode, convert, scale, and an output video's encoder). Threads that have ended are not
/// counted. Linux only (`/proc/self/task`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpuSplit {
    /// The main thread and the `safeuav*` threads.
    pub ours: Duration,
    /// Every other thread.
    pub others: Duration,
}

impl CpuSplit {
    /// The split now; `None` where `/proc/self/task` cannot be read.
    pub fn now() -> Option<CpuSplit> {
        #[cfg(target_os = "linux")]
        {
            // SAFETY: sysconf reads a constant of the system.
            let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
            let tick = if tick > 0 { tick as f64 } else { 100.0 };
            let pid = std::process::id().to_string();
            let mut split = CpuSplit::default();
            for entry in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
                let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else { continue };
                // tid (comm) state ...: the name may hold spaces and parentheses; it ends at the last ')'.
                let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else { continue };
                let comm = &stat[open + 1..close];
                let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
                // After the name: state is field 3 of stat(5), utime 14 and stime 15.
                let (Some(u), Some(s)) =
                    (fields.get(11).and_then(|v| v.parse::<u64>().ok()), fields.get(12).and_then(|v| v.parse::<u64>().ok()))
                else {
                    continue;
                };
                let t = Duration::from_secs_f64((u + s) as f64 / tick);
                if entry.file_name().to_str() == Some(pid.as_str()) || comm.starts_with("safeuav") {
                    split.ours += t;
                } else {
                    split.others += t;
                }
            }
            Some(split)
        }
        #[cfg(not(target_os = "linux"))]
        {
            None
        }
    }

    /// The time spent between `earlier` and this split.
    pub fn since(&self, earlier: &CpuSplit) -> CpuSplit {
        CpuSplit { ours: self.ours.saturating_sub(earlier.ours), others: self.others.saturating_sub(earlier.others) }
    }

    /// The share of the CPU time in the other (GStreamer's) threads, 0..=1.
    pub fn others_share(&self) -> Option<f64> {
        let total = (self.ours + self.others).as_secs_f64();
        (total > 0.0).then(|| self.others.as_secs_f64() / total)
    }
}

/// The share of this process's CPU time so far in GStreamer's threads ([`CpuSplit`]).
pub fn cpu_share_outside() -> Option<f64> {
    CpuSplit::now()?.others_share()
}

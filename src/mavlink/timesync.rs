//! Clocks and MAVLink TIMESYNC.
//!
//! safeuav's clock ([`Clock`]) is monotonic, in microseconds from one second before the link
//! opened (never 0: a TIMESYNC `tc1` of 0 means "a request"). `LANDING_TARGET.time_usec` is a
//! frame's capture time in it.
//!
//! Both directions of TIMESYNC are spoken:
//! - the autopilot's requests (`tc1 = 0`, `ts1` its time) are answered with `tc1` = safeuav's time
//!   in nanoseconds: PX4 estimates from them the offset it adds to a `LANDING_TARGET.time_usec`
//!   (`Timesync::sync_stamp`: `time_usec + offset`, once converged) to get the capture time in its
//!   own clock;
//! - safeuav's own requests, answered by the autopilot (PX4 and ArduPilot both answer), give the
//!   offset that puts the vehicle's `time_boot_ms` stamps on safeuav's clock ([`Offset`]), so the
//!   state a frame is matched with is the state at the frame's time, not at its arrival.

use std::collections::VecDeque;
use std::time::Instant;

/// Microseconds before the link opened that the clock starts at.
pub const CLOCK_START_US: u64 = 1_000_000;

/// safeuav's monotonic clock.
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    epoch: Instant,
}

impl Clock {
    /// A clock reading [`CLOCK_START_US`] now.
    pub fn new() -> Clock {
        Clock { epoch: Instant::now() }
    }

    /// Microseconds.
    pub fn now_us(&self) -> u64 {
        self.us_at(Instant::now())
    }

    /// Microseconds at `t` (the epoch's reading for instants before it).
    pub fn us_at(&self, t: Instant) -> u64 {
        CLOCK_START_US + t.saturating_duration_since(self.epoch).as_micros() as u64
    }

    /// Nanoseconds (for TIMESYNC).
    pub fn now_ns(&self) -> i64 {
        (CLOCK_START_US as i64) * 1000 + self.epoch.elapsed().as_nanos() as i64
    }
}

impl Default for Clock {
    fn default() -> Self {
        Clock::new()
    }
}

/// Round trips longer than this are not used (their midpoint says little).
pub const MAX_RTT_NS: i64 = 100_000_000;
/// Samples kept.
pub const SAMPLES: usize = 16;
/// Our requests remembered (answers to others are not ours).
pub const PENDING: usize = 16;

/// The autopilot's clock minus ours, from TIMESYNC round trips: the offset of the round trip with
/// the least delay among the last [`SAMPLES`] (robust to one slow answer).
#[derive(Clone, Debug, Default)]
pub struct Offset {
    pending: VecDeque<i64>,
    samples: VecDeque<(i64, i64)>,
    /// Answers that matched a request of ours.
    pub answered: u64,
}

impl Offset {
    /// Remembers a request sent with `ts1` (our nanoseconds).
    pub fn sent(&mut self, ts1: i64) {
        if self.pending.len() == PENDING {
            self.pending.pop_front();
        }
        self.pending.push_back(ts1);
    }

    /// An answer: `tc1` the autopilot's nanoseconds, `ts1` ours as sent, `now` ours on arrival.
    /// Returns whether it answered a request of ours.
    pub fn answer(&mut self, tc1: i64, ts1: i64, now: i64) -> bool {
        let Some(i) = self.pending.iter().position(|&t| t == ts1) else { return false };
        self.pending.remove(i);
        self.answered += 1;
        let rtt = now - ts1;
        if !(0..=MAX_RTT_NS).contains(&rtt) || tc1 <= 0 {
            return true;
        }
        let offset = tc1 - (ts1 + rtt / 2);
        if self.samples.len() == SAMPLES {
            self.samples.pop_front();
        }
        self.samples.push_back((offset, rtt));
        true
    }

    /// The autopilot's clock minus ours, nanoseconds, once a round trip has been measured.
    pub fn offset_ns(&self) -> Option<i64> {
        self.samples.iter().min_by_key(|(_, rtt)| *rtt).map(|(o, _)| *o)
    }

    /// The least round trip kept, nanoseconds.
    pub fn rtt_ns(&self) -> Option<i64> {
        self.samples.iter().map(|(_, rtt)| *rtt).min()
    }

    /// The autopilot's `remote_us` on our clock, if an offset is known and the result is within
    /// `[arrival - 1 s, arrival + 20 ms]` of our `arrival_us` (a later stamp cannot be, an older one
    /// is a clock jump or a reboot); else `arrival_us`. The bool says whether it was converted.
    pub fn to_local_us(&self, remote_us: u64, arrival_us: u64) -> (u64, bool) {
        let Some(offset) = self.offset_ns() else { return (arrival_us, false) };
        let local = remote_us as i128 - (offset / 1000) as i128;
        let (lo, hi) = (arrival_us as i128 - 1_000_000, arrival_us as i128 + 20_000);
        if (lo..=hi).contains(&local) {
            (local as u64, true)
        } else {
            (arrival_us, false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_from_the_fastest_round_trip() {
        let mut o = Offset::default();
        assert_eq!(o.offset_ns(), None);
        // The autopilot's clock runs 5 s ahead of ours.
        let ahead = 5_000_000_000i64;
        o.sent(1_000);
        // 2 ms each way.
        assert!(o.answer(1_000 + 2_000_000 + ahead, 1_000, 1_000 + 4_000_000));
        assert_eq!(o.offset_ns(), Some(ahead));
        // A slow answer (30 ms out, 2 ms back) does not move it.
        o.sent(10_000_000);
        assert!(o.answer(10_000_000 + 30_000_000 + ahead, 10_000_000, 10_000_000 + 32_000_000));
        assert_eq!(o.offset_ns(), Some(ahead));
        // Not ours, or answered twice: ignored.
        assert!(!o.answer(77, 5, 9));
        assert!(!o.answer(1_000 + ahead, 1_000, 2_000));
        assert_eq!(o.answered, 2);
        // Stamps move onto our clock when plausible.
        let arrival = 20_000_000u64;
        assert_eq!(o.to_local_us(arrival - 3_000 + 5_000_000, arrival), (arrival - 3_000, true));
        assert_eq!(o.to_local_us(arrival + 5_000_000 + 900_000, arrival), (arrival, false));
    }

    #[test]
    fn the_clock_never_reads_zero() {
        let c = Clock::new();
        assert!(c.now_us() >= CLOCK_START_US && c.now_ns() >= (CLOCK_START_US as i64) * 1000);
    }
}

//! The vehicle's state as it arrives over the link: bounded time series of attitude, local
//! position and height above ground, each sample checked on arrival (a value no vehicle has is
//! kept as a bad sample, which poisons the series around it instead of being skipped), and the
//! state at a frame's time from them ([`StateStore::at`]): interpolated between the samples either
//! side, or the nearest sample within the maximum age; else a reason, never a guess.

use crate::landing::mavlink::{rangefinder_height, VehicleState};
use crate::landing::MAX_ALTITUDE_M;
use std::collections::VecDeque;

/// Samples kept per series (memory stays bounded whatever arrives).
pub const SERIES_CAP: usize = 256;

/// Where the height above ground comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeightSource {
    /// A downward `DISTANCE_SENSOR` (tilt-compensated), else `ALTITUDE.bottom_clearance`.
    Sensor,
    /// `GLOBAL_POSITION_INT.relative_alt`: the height above home, true only over ground at home's level.
    Home,
}

impl HeightSource {
    /// From `sensor` or `home`.
    pub fn parse(s: &str) -> crate::Result<HeightSource> {
        match s {
            "sensor" => Ok(HeightSource::Sensor),
            "home" => Ok(HeightSource::Home),
            _ => Err(crate::Error::InvalidArgument(format!("--height-source: expected sensor or home, found '{s}'"))),
        }
    }
}

/// One time series: (our microseconds, value or a bad sample), in time order.
#[derive(Clone, Debug)]
pub struct Series<T> {
    samples: VecDeque<(u64, Option<T>)>,
}

impl<T> Default for Series<T> {
    fn default() -> Self {
        Series { samples: VecDeque::new() }
    }
}

/// What a series says at an instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lookup<T> {
    /// A value.
    Value(T),
    /// Nothing ever arrived.
    Missing,
    /// Nothing within the maximum age.
    Stale,
    /// A bad sample where the value would come from.
    Bad,
}

/// Linear interpolation (angles the short way round).
pub trait Lerp: Copy {
    /// `a + (b - a) s`.
    fn lerp(a: Self, b: Self, s: f64) -> Self;
}

impl Lerp for f32 {
    fn lerp(a: f32, b: f32, s: f64) -> f32 {
        (a as f64 + (b as f64 - a as f64) * s) as f32
    }
}

impl Lerp for [f32; 3] {
    fn lerp(a: Self, b: Self, s: f64) -> Self {
        [0, 1, 2].map(|k| f32::lerp(a[k], b[k], s))
    }
}

/// Roll, pitch, yaw in radians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Attitude(pub [f32; 3]);

impl Lerp for Attitude {
    fn lerp(a: Self, b: Self, s: f64) -> Self {
        let tau = std::f64::consts::TAU;
        Attitude([0, 1, 2].map(|k| {
            let (x, y) = (a.0[k] as f64, b.0[k] as f64);
            let d = (y - x + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI;
            let v = x + d * s;
            (if k == 1 { v } else { (v + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI }) as f32
        }))
    }
}

impl<T: Lerp> Series<T> {
    /// Adds a sample at `t_us`; one older than the newest is dropped (out of order).
    pub fn push(&mut self, t_us: u64, value: Option<T>) {
        if self.samples.back().is_some_and(|(last, _)| t_us < *last) {
            return;
        }
        if self.samples.len() == SERIES_CAP {
            self.samples.pop_front();
        }
        self.samples.push_back((t_us, value));
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The newest sample's time.
    pub fn newest_us(&self) -> Option<u64> {
        self.samples.back().map(|(t, _)| *t)
    }

    /// The value at `t_us`: interpolated between the samples either side when they are at most
    /// `2 max_age_us` apart, else the nearer of them if within `max_age_us`.
    pub fn at(&self, t_us: u64, max_age_us: u64) -> Lookup<T> {
        if self.samples.is_empty() {
            return Lookup::Missing;
        }
        let i = self.samples.partition_point(|(t, _)| *t <= t_us);
        let before = i.checked_sub(1).map(|j| self.samples[j]);
        let after = self.samples.get(i).copied();
        let within = |s: Option<(u64, Option<T>)>| s.filter(|(t, _)| t.abs_diff(t_us) <= max_age_us);
        let value = |v: Option<T>| v.map_or(Lookup::Bad, Lookup::Value);
        match (before, after) {
            (Some((ta, a)), Some((tb, b))) if tb - ta <= 2 * max_age_us => match (a, b) {
                (Some(a), Some(b)) => Lookup::Value(T::lerp(a, b, if tb > ta { (t_us - ta) as f64 / (tb - ta) as f64 } else { 0.0 })),
                _ => Lookup::Bad,
            },
            _ => match (within(before), within(after)) {
                (Some((ta, a)), Some((tb, b))) => value(if t_us - ta <= tb - t_us { a } else { b }),
                (Some((_, v)), None) | (None, Some((_, v))) => value(v),
                (None, None) => Lookup::Stale,
            },
        }
    }
}

/// A downward rangefinder sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range(pub f32);

impl Lerp for Range {
    fn lerp(a: Self, b: Self, s: f64) -> Self {
        Range(f32::lerp(a.0, b.0, s))
    }
}

/// Everything the link has heard of the vehicle.
#[derive(Clone, Debug, Default)]
pub struct StateStore {
    /// `ATTITUDE`.
    pub attitude: Series<Attitude>,
    /// `LOCAL_POSITION_NED` x, y, z.
    pub position: Series<[f32; 3]>,
    /// A downward `DISTANCE_SENSOR`'s slant range, metres.
    pub range: Series<Range>,
    /// `ALTITUDE.bottom_clearance`, metres.
    pub clearance: Series<f32>,
    /// `GLOBAL_POSITION_INT.relative_alt`, metres.
    pub relative_alt: Series<f32>,
    /// The rangefinder id followed (the first downward one heard).
    pub range_id: Option<u8>,
}

fn word<T>(l: &Lookup<T>) -> &'static str {
    match l {
        Lookup::Missing => "missing",
        Lookup::Stale => "stale",
        _ => "bad",
    }
}

/// What a state lookup found missing.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoState(pub String);

impl StateStore {
    /// `ATTITUDE`: roll and yaw within ±pi (yaw to 2 pi: some send 0..2 pi), pitch within ±pi/2.
    pub fn attitude(&mut self, t_us: u64, roll: f32, pitch: f32, yaw: f32) {
        let pi = std::f32::consts::PI + 1e-3;
        let ok = [roll, pitch, yaw].iter().all(|v| v.is_finite()) && roll.abs() <= pi && pitch.abs() <= pi / 2.0 && yaw.abs() <= 2.0 * pi;
        self.attitude.push(t_us, ok.then_some(Attitude([roll, pitch, yaw])));
    }

    /// `LOCAL_POSITION_NED`: finite and within 10,000 km.
    pub fn position(&mut self, t_us: u64, p: [f32; 3]) {
        let ok = p.iter().all(|v| v.is_finite() && v.abs() <= 1e7);
        self.position.push(t_us, ok.then_some(p));
    }

    /// `DISTANCE_SENSOR` (centimetres): downward (`MAV_SENSOR_ROTATION_PITCH_270`) only, one
    /// sensor; a reading outside its own [min, max] or of signal quality 1 (invalid) is bad.
    pub fn distance_sensor(&mut self, t_us: u64, id: u8, downward: bool, current_cm: u16, min_cm: u16, max_cm: u16, quality: u8) {
        if !downward || self.range_id.is_some_and(|r| r != id) {
            return;
        }
        self.range_id = Some(id);
        let ok = min_cm < max_cm && (min_cm..=max_cm).contains(&current_cm) && current_cm > 0 && quality != 1;
        self.range.push(t_us, ok.then_some(Range(current_cm as f32 / 100.0)));
    }

    /// `ALTITUDE.bottom_clearance`: NaN (not given) is ignored; non-positive or beyond the pose
    /// limit is bad.
    pub fn altitude(&mut self, t_us: u64, bottom_clearance: f32) {
        if bottom_clearance.is_nan() {
            return;
        }
        let ok = bottom_clearance > 0.0 && bottom_clearance <= MAX_ALTITUDE_M;
        self.clearance.push(t_us, ok.then_some(bottom_clearance));
    }

    /// `GLOBAL_POSITION_INT.relative_alt` (millimetres).
    pub fn global_position(&mut self, t_us: u64, relative_alt_mm: i32) {
        let m = relative_alt_mm as f32 / 1000.0;
        self.relative_alt.push(t_us, (m > 0.0 && m <= MAX_ALTITUDE_M).then_some(m));
    }

    /// The vehicle's state at `t_us`: attitude and height required, the local position when
    /// `need_position` (PX4), each from samples within `max_age_us`.
    pub fn at(&self, t_us: u64, max_age_us: u64, source: HeightSource, need_position: bool) -> Result<VehicleState, NoState> {
        let why = |what: &str, l: &str| NoState(format!("{what} {l}"));
        let attitude = match self.attitude.at(t_us, max_age_us) {
            Lookup::Value(a) => a.0,
            l => return Err(why("attitude", word(&l))),
        };
        let height = match source {
            HeightSource::Sensor => match (self.range.at(t_us, max_age_us), self.clearance.at(t_us, max_age_us)) {
                (Lookup::Value(r), _) => rangefinder_height(r.0, attitude),
                (_, Lookup::Value(c)) => c,
                (l, Lookup::Missing) => return Err(why("height", word(&l))),
                (Lookup::Missing, l) => return Err(why("height", word(&l))),
                (l, _) => return Err(why("height", word(&l))),
            },
            HeightSource::Home => match self.relative_alt.at(t_us, max_age_us) {
                Lookup::Value(h) => h,
                l => return Err(why("height", word(&l))),
            },
        };
        let position = match self.position.at(t_us, max_age_us) {
            Lookup::Value(p) => Some(p),
            l if need_position => return Err(why("local position", word(&l))),
            _ => None,
        };
        Ok(VehicleState { time_usec: t_us, attitude_rad: Some(attitude), position_ned_m: position, height_m: Some(height) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_interpolate_hold_and_go_stale() {
        let mut s = Series::<f32>::default();
        assert_eq!(s.at(5, 10), Lookup::Missing);
        s.push(100, Some(1.0));
        s.push(120, Some(3.0));
        assert_eq!(s.at(110, 50), Lookup::Value(2.0));
        assert_eq!(s.at(150, 50), Lookup::Value(3.0));
        assert_eq!(s.at(171, 50), Lookup::Stale);
        assert_eq!(s.at(60, 50), Lookup::Value(1.0));
        s.push(90, Some(9.0)); // out of order: dropped
        assert_eq!(s.len(), 2);
        s.push(130, None);
        assert_eq!(s.at(125, 50), Lookup::Bad);
        assert_eq!(s.at(121, 50), Lookup::Bad);
        for t in 0..1000 {
            s.push(200 + t, Some(0.0));
        }
        assert_eq!(s.len(), SERIES_CAP);
    }

    #[test]
    fn yaw_interpolates_the_short_way() {
        let a = Attitude([0.0, 0.0, 3.1]);
        let b = Attitude([0.0, 0.0, -3.1]);
        let m = Attitude::lerp(a, b, 0.5);
        assert!((m.0[2].abs() - std::f32::consts::PI).abs() < 1e-3, "{m:?}");
    }

    #[test]
    fn state_needs_fresh_sane_parts() {
        let mut st = StateStore::default();
        assert_eq!(st.at(1000, 100, HeightSource::Sensor, true).unwrap_err().0, "attitude missing");
        st.attitude(1000, 0.1, 0.0, 0.0);
        assert_eq!(st.at(1000, 100, HeightSource::Sensor, true).unwrap_err().0, "height missing");
        st.distance_sensor(1000, 0, true, 5000, 20, 4000, 100); // beyond its own max
        assert_eq!(st.at(1000, 100, HeightSource::Sensor, true).unwrap_err().0, "height bad");
        st.distance_sensor(1010, 0, true, 3000, 20, 4000, 0);
        st.distance_sensor(1010, 1, true, 100, 20, 4000, 0); // another sensor: ignored
        st.distance_sensor(1011, 0, false, 100, 20, 4000, 0); // not downward: ignored
        assert_eq!(st.at(1010, 100, HeightSource::Sensor, true).unwrap_err().0, "local position missing");
        let v = st.at(1010, 100, HeightSource::Sensor, false).unwrap();
        assert!((v.height_m.unwrap() - 30.0 * 0.1f32.cos()).abs() < 1e-4 && v.position_ned_m.is_none());
        st.position(1010, [1.0, 2.0, -30.0]);
        assert!(st.at(1010, 100, HeightSource::Sensor, true).is_ok());
        assert_eq!(st.at(1200, 100, HeightSource::Sensor, true).unwrap_err().0, "attitude stale");
        st.attitude(1300, f32::NAN, 0.0, 0.0);
        st.attitude(1301, 0.0, 2.0, 0.0);
        st.attitude(1302, 9.0, 0.0, 0.0);
        assert_eq!(st.at(1301, 100, HeightSource::Sensor, true).unwrap_err().0, "attitude bad");
        // ALTITUDE stands in for a missing rangefinder; NaN clearance is "not given".
        let mut st = StateStore::default();
        st.attitude(10, 0.0, 0.0, 0.0);
        st.altitude(10, f32::NAN);
        assert_eq!(st.at(10, 100, HeightSource::Sensor, false).unwrap_err().0, "height missing");
        st.altitude(10, 25.0);
        assert_eq!(st.at(10, 100, HeightSource::Sensor, false).unwrap().height_m, Some(25.0));
        st.altitude(20, -3.0);
        assert_eq!(st.at(20, 100, HeightSource::Sensor, false).unwrap_err().0, "height bad");
        st.global_position(20, 40_000);
        assert_eq!(st.at(20, 100, HeightSource::Home, false).unwrap().height_m, Some(40.0));
    }
}

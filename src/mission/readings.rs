//! Which readings are observations. A reading counts for the interval it
//! covers, not for when it arrived: its stamp, mapped through the sensor's
//! learnt clock, places its interval in the drone's track
//! ([`super::timing`]). One inside the current hover is the observation,
//! however late it arrived; one overlapping a move, or taken at a cell
//! after that cell's observation, is set aside on record (not a fault); one
//! older than the hover before this one, or stamped ahead of the clock, is
//! refused. A reading without a stamp (a serial line) counts once it
//! arrived a sampling interval after the hover began.
//!
//! Readings come from one component: PX4 republishes every NAMED_VALUE_INT
//! it hears as a NAMED_VALUE_FLOAT of the autopilot's own, stamped with its
//! boot clock, so a sensor on PX4's ground-station link arrives twice on
//! the companion's link, on two clocks. The mission keeps to the first
//! component heard, and to a sensor's own component over the autopilot's.

use super::Mission;
use super::refusals::{JITTER_WALL_S, ReadingFault, check_value};
use super::timing::Place;
use crate::sensor::Reading;

/// Soft edges of a reading's interval against the track, sampling intervals.
pub const EDGE_INTERVALS: f64 = 0.05;
/// The arrival rule: a reading without a stamp counts once it arrived this
/// many sampling intervals after the hover began.
pub const ARRIVAL_INTERVALS: f64 = 0.98;
/// MAV_COMP_ID_AUTOPILOT1, when the link has not named the autopilot's.
const AUTOPILOT_COMPONENT: u8 = 1;

impl Mission<'_> {
    /// Whether `r` is the current hover's observation; anything else is
    /// counted, and logged one by one (but readings before take-off).
    pub(super) fn take(&mut self, r: &Reading) -> bool {
        if !self.of_the_sensor(r) {
            return false;
        }
        let s = &self.cfg.sensor;
        if let Err(fault) = check_value(r.hits, s.max_hits) {
            self.refuse(r.hits, fault);
            return false;
        }
        let before_takeoff = self.airborne_at.is_none_or(|t| r.received < t);
        let stamp_ms = r.sensor_time_ms.filter(|_| s.max_delay_s > 0.0);
        let Some(ms) = stamp_ms else {
            if before_takeoff {
                self.refusals.set_aside.before_takeoff += 1;
                return false;
            }
            let after = self.vehicle.wall(ARRIVAL_INTERVALS * s.sample_s);
            let due = self.refusals.hover_since.is_some_and(|h| r.received >= h + after);
            return due && self.refusals.track.awaiting_observation();
        };
        let rate = self.vehicle_rate();
        let local_s = r.received.saturating_duration_since(self.t0).as_secs_f64() * rate;
        let sensor_s = f64::from(ms) / 1e3;
        let tolerance_s = s.max_delay_s.max(JITTER_WALL_S * rate);
        let (interval_s, edge_s) = (s.sample_s, EDGE_INTERVALS * s.sample_s);
        let stamp = match self.refusals.clock.stamp(local_s, sensor_s, tolerance_s, interval_s) {
            Ok(stamp) => stamp,
            Err(_) => {
                self.refuse(r.hits, ReadingFault::ClockAhead);
                return false;
            }
        };
        if stamp.relearnt {
            self.record(&format!(
                "the sensor's clock restarted: learnt anew (offset {:.3} s)",
                stamp.offset_s
            ));
        }
        if before_takeoff {
            self.refusals.set_aside.before_takeoff += 1;
            return false;
        }
        let end_s = sensor_s + stamp.offset_s;
        let start_s = end_s - interval_s;
        let span = format!("{start_s:.2}-{end_s:.2} s, arrived {:.2} s after its end", local_s - end_s);
        match self.refusals.track.place(start_s, end_s, edge_s) {
            Some(Place::Hover) => true,
            Some(Place::Moving) => {
                self.refusals.set_aside.moving += 1;
                self.log_only(&format!("sensor reading {} set aside: taken while moving ({span})", r.hits));
                false
            }
            Some(Place::AfterObservation((i, j))) => {
                self.refusals.set_aside.after_observation += 1;
                let what = format!(
                    "sensor reading {} set aside: taken at cell ({i}, {j}) outside the hover observed ({span})",
                    r.hits
                );
                self.log_only(&what);
                false
            }
            Some(Place::Late) | None => {
                self.refuse(r.hits, ReadingFault::Late);
                false
            }
        }
    }

    /// Whether `r` comes from the sensor's component: the first heard, or
    /// a sensor's own component over the autopilot's relay of it.
    fn of_the_sensor(&mut self, r: &Reading) -> bool {
        // A configured component is filtered by the sensor itself.
        let Some(c) = r.component_id.filter(|_| self.cfg.sensor.source_component.is_none()) else {
            return true;
        };
        let autopilot = self.vehicle.link().status().vehicle.map_or(AUTOPILOT_COMPONENT, |v| v.1);
        match self.refusals.source {
            Some(s) if s == c => true,
            None => {
                self.refusals.source = Some(c);
                true
            }
            Some(s) if s == autopilot => {
                // The sensor's own readings: its clock, not the relay's.
                self.refusals.source = Some(c);
                self.refusals.clock = Default::default();
                self.note(&format!(
                    "sensor readings from component {c}: keeping to them, not to the autopilot's relay (component {s})"
                ));
                true
            }
            Some(s) => {
                self.refusals.set_aside.other_source += 1;
                if self.refusals.set_aside.other_source == 1 {
                    let relay = if c == autopilot { ", the autopilot's relay of them" } else { "" };
                    self.note(&format!(
                        "sensor readings also from component {c}{relay}: ignored, keeping to component {s}"
                    ));
                }
                false
            }
        }
    }

    /// A flight-log event that the console shows only at debug level (one
    /// per reading set aside, several a step).
    pub(super) fn log_only(&mut self, what: &str) {
        tracing::debug!(t_s = self.t_s(), "{what}");
        let rec = super::flightlog::LogRecord::Event { t_s: self.t_s(), what: what.to_string() };
        if let Some(log) = &mut self.log
            && let Err(e) = log.append(&rec)
        {
            tracing::error!(error = %e, "cannot write the flight log");
        }
    }
}

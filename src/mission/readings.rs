//! Which readings are observations. A reading counts for the interval it
//! covers, not for when it arrived: its stamp, mapped through the sensor's
//! learnt clock, places its interval in the drone's track
//! ([`super::timing`]). One inside the current hover is the observation,
//! however late it arrived; one overlapping a move, or taken at a cell
//! after that cell's observation, is set aside on record (not a fault), and
//! so is one taken on the ground before the climb, however late it
//! arrives (the first readings of a stream PX4 starts forwarding only
//! after take-off); one older than the hover before this one, or stamped
//! ahead of the clock, is refused. A reading without a stamp (a serial
//! line) counts once it arrived a sampling interval after the hover began.
//!
//! Readings come from one component: PX4 republishes every NAMED_VALUE_INT
//! it hears as a NAMED_VALUE_FLOAT of the autopilot's own, stamped with its
//! boot clock, so a sensor on PX4's ground-station link arrives twice on
//! the companion's link, on two clocks. The mission keeps to a sensor's own
//! component while it keeps arriving, and to the autopilot's relay while it
//! does not (PX4 behind a router does not always forward the sensor's own
//! frames to the onboard link); a switch resets the learnt clock.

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
/// Sampling intervals without a reading from the sensor's own component
/// after which the autopilot's relay of it is used instead: longer than a
/// burst of late readings, shorter than the silent windows a cell allows.
pub const FALLBACK_INTERVALS: f64 = 5.0;

impl Mission<'_> {
    /// Whether `r` is the current hover's observation; anything else is
    /// counted, and logged one by one (but readings before take-off).
    pub(super) fn take(&mut self, r: &Reading) -> bool {
        if let Some(w) = &r.window {
            // Every raw sample is on record, whatever becomes of the count.
            let window = w.as_ref().clone();
            self.append(&super::flightlog::LogRecord::Samples {
                t_s: self.t_s(),
                component_id: r.component_id,
                window,
            });
        }
        let Some((relay, used)) = self.of_the_sensor(r) else { return false };
        let s = &self.cfg.sensor;
        let rate = self.vehicle_rate();
        let local_s = r.received.saturating_duration_since(self.t0).as_secs_f64() * rate;
        let tolerance_s = s.max_delay_s.max(JITTER_WALL_S * rate);
        let (interval_s, edge_s) = (s.sample_s, EDGE_INTERVALS * s.sample_s);
        if !used {
            // The relay's copy while the sensor's own arrive: it only keeps
            // the relay's clock current (each stream has its own clock).
            if let Some(ms) = r.sensor_time_ms.filter(|_| r.hits.is_finite()) {
                let _ = self.refusals.clocks[1].stamp(local_s, f64::from(ms) / 1e3, tolerance_s, interval_s);
            }
            return false;
        }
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
            let since_s = self.refusals.track.awaiting_since_s();
            return since_s.is_some_and(|h| local_s >= h + ARRIVAL_INTERVALS * interval_s);
        };
        let sensor_s = f64::from(ms) / 1e3;
        // Each stream keeps its own clock: the sensor's, and the relay's.
        let stamp = match self.refusals.clocks[usize::from(relay)].stamp(
            local_s,
            sensor_s,
            tolerance_s,
            interval_s,
        ) {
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
            Some(Place::BeforeTakeoff) => {
                self.refusals.set_aside.before_takeoff += 1;
                false
            }
            Some(Place::Late) | None => {
                self.refuse(r.hits, ReadingFault::Late);
                false
            }
        }
    }

    /// Which stream `r` belongs to (`true`: the autopilot's relay) and
    /// whether it counts: the sensor's own component (or none: serial)
    /// always, the relay only while the sensor's own frames do not arrive
    /// (PX4 behind a router does not always forward them to every link);
    /// `None` for another sensor component.
    fn of_the_sensor(&mut self, r: &Reading) -> Option<(bool, bool)> {
        // A configured component is filtered by the sensor itself.
        let Some(c) = r.component_id.filter(|_| self.cfg.sensor.source_component.is_none()) else {
            return Some((false, true));
        };
        let autopilot = self.vehicle.link().status().vehicle.map_or(AUTOPILOT_COMPONENT, |v| v.1);
        let now_s = r.received.saturating_duration_since(self.t0).as_secs_f64() * self.vehicle_rate();
        let w = &mut self.refusals;
        if c != autopilot {
            if let Some(s) = w.sensor_component.filter(|s| *s != c) {
                w.set_aside.other_source += 1;
                if w.set_aside.other_source == 1 {
                    self.note(&format!(
                        "sensor readings also from component {c}: ignored, keeping to component {s}"
                    ));
                }
                return None;
            }
            w.sensor_component = Some(c);
            w.sensor_heard_s = Some(now_s);
            if w.on_relay != Some(false) {
                let first = w.on_relay.is_none();
                w.on_relay = Some(false);
                if !first {
                    self.switched(&format!(
                        "sensor readings from component {c}: keeping to them, not to the autopilot's relay (component {autopilot})"
                    ));
                }
            }
            return Some((false, true));
        }
        let quiet_s = w.sensor_heard_s.map_or(f64::INFINITY, |t| now_s - t);
        if quiet_s <= FALLBACK_INTERVALS * self.cfg.sensor.sample_s {
            w.set_aside.other_source += 1;
            if !w.relay_noted {
                w.relay_noted = true;
                self.note(&format!(
                    "sensor readings also from component {c}, the autopilot's relay of them: ignored while the sensor's own arrive"
                ));
            }
            return Some((true, false));
        }
        if w.on_relay != Some(true) {
            w.on_relay = Some(true);
            if let Some(s) = w.sensor_component {
                self.switched(&format!(
                    "no sensor reading from component {s} for {quiet_s:.1} s: using the autopilot's relay (component {c})"
                ));
            }
        }
        Some((true, true))
    }

    /// A switch between the sensor's own readings and the relay's: an event
    /// the first two times, then in the log only.
    fn switched(&mut self, what: &str) {
        self.refusals.switches += 1;
        if self.refusals.switches <= 2 {
            self.note(what);
        } else {
            self.log_only(what);
        }
    }

    /// A flight-log event that the console shows only at debug level (one
    /// per reading set aside, several a step).
    pub(super) fn log_only(&mut self, what: &str) {
        tracing::debug!(t_s = self.t_s(), "{what}");
        self.append(&super::flightlog::LogRecord::Event { t_s: self.t_s(), what: what.to_string() });
    }

    /// Appends `rec` to the flight log, if one is open; a failed write is
    /// reported, never fatal (the mission goes on, the next write retries).
    fn append(&mut self, rec: &super::flightlog::LogRecord) {
        if let Some(log) = &mut self.log
            && let Err(e) = log.append(rec)
        {
            tracing::error!(error = %e, "cannot write the flight log");
        }
    }
}

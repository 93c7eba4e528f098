//! The in-flight failsafes and the final safe state: link watchdog,
//! operator override, geofence, battery, and what the vehicle is left doing
//! when the mission ends.

use super::config::{Finish, ShutdownAction};
use super::{End, Mission, Stop};
use crate::vehicle::FlightMode;
use std::time::Duration;
use tokio::time::Instant;

impl Mission<'_> {
    /// The in-flight failsafes: link watchdog, operator override, geofence.
    /// `Ok(true)` when control was interrupted and then regained.
    pub(super) async fn guard(&mut self) -> Result<bool, Stop> {
        self.note_refusals();
        if !self.flying {
            return Ok(false);
        }
        if self.link_stale() {
            self.link_lost().await?;
            return Ok(true);
        }
        let t = self.vehicle.telemetry();
        if let Some(mode) = t.mode
            && mode != FlightMode::External
        {
            return self.overridden(mode).await.map(|()| true);
        }
        // Refused samples leave the last valid position in place, so a
        // glitch is not a breach; a position that stays invalid is its own failsafe.
        let age_s = t.pos_m.map_or(f64::INFINITY, |(_, at)| self.vehicle.since_s(at));
        if age_s > self.cfg.survey.position_timeout_s {
            let n = self.vehicle.link().status().refused.position;
            self.event(&format!(
                "position invalid: no valid local position for {age_s:.1} s ({n} samples refused); holding, then returning"
            ));
            return Err(Stop::Return("position invalid".into()));
        }
        if let (Some(map), Some((p, _))) = (self.map, t.pos_m) {
            let s = &self.cfg.survey;
            if !map.inside([p[0], p[1]], s.geofence_margin_m) || -p[2] > s.max_altitude_m {
                self.event(&format!(
                    "geofence: vehicle at N {:.1} E {:.1} alt {:.1} m; holding, then returning",
                    p[0], p[1], -p[2]
                ));
                return Err(Stop::Return("geofence breached".into()));
            }
        }
        Ok(false)
    }

    /// Someone else changed the mode: stop commanding at once and never
    /// fight them; resume only if they give control back (when configured).
    pub(super) async fn overridden(&mut self, mode: FlightMode) -> Result<(), Stop> {
        let setpoint = self.vehicle.link().setpoint();
        self.vehicle.link().set_setpoint(None, Duration::ZERO);
        self.event(&format!("operator override: mode {mode:?}; stopped commanding"));
        let s = &self.cfg.survey;
        if !s.resume_after_override {
            self.flying = false;
            return Err(Stop::Override(format!("operator override ({mode:?})")));
        }
        let wait_s = s.override_wait_s;
        let back = tokio::select! {
            _ = self.cancel.cancelled() => return Err(Stop::Cancelled),
            b = self.vehicle.wait_until(wait_s, |t| t.mode == Some(FlightMode::External)) => b,
        };
        if !back {
            self.flying = false;
            return Err(Stop::Override(format!("operator override ({mode:?}), control not given back")));
        }
        self.vehicle.link().set_setpoint(setpoint, self.vehicle.wall(1.0));
        self.event("control given back: resuming the survey");
        Ok(())
    }

    pub(super) fn battery_low(&self) -> Option<String> {
        let t = self.vehicle.telemetry();
        let s = &self.cfg.survey;
        match (t.battery_pct, t.battery_v) {
            (Some(p), _) if s.rtl_battery_pct > 0.0 && p < s.rtl_battery_pct => {
                Some(format!("battery {p:.0}%"))
            }
            (_, Some(v)) if s.rtl_battery_v > 0.0 && v < s.rtl_battery_v => Some(format!("battery {v:.2} V")),
            _ => None,
        }
    }

    pub(super) fn link_stale(&self) -> bool {
        let timeout = self.cfg.link.heartbeat_timeout_s;
        // Any message from the autopilot counts: on a lossy radio one lost
        // heartbeat in a row is common, a silent second of 10 Hz telemetry is not.
        let t = self.vehicle.telemetry();
        t.heartbeat_at.is_none() || t.heard_at.is_none_or(|h| self.vehicle.since_s(h) > timeout)
    }

    /// The link watchdog fired: stop commanding, keep the belief, wait for
    /// the link; on its return re-check mode and position, then resume or end.
    pub(super) async fn link_lost(&mut self) -> Result<(), Stop> {
        let setpoint = self.vehicle.link().setpoint();
        self.vehicle.link().set_setpoint(None, Duration::ZERO);
        self.event("autopilot link lost: stopped commanding, waiting");
        let wait_s = self.cfg.link.lost_wait_s;
        let v = self.vehicle.clone();
        // Back: a heartbeat within the last 1.5 vehicle seconds.
        let back = tokio::select! {
            _ = self.cancel.cancelled() => return Err(Stop::Cancelled),
            b = self.vehicle.wait_until(wait_s, |t| t.heard_at.is_some_and(|h| v.since_s(h) < 0.5)) => b,
        };
        if !back {
            return Err(Stop::Failed(format!("autopilot link lost for {wait_s} s")));
        }
        // Let fresh telemetry arrive before judging the vehicle's state.
        let fresh = Instant::now();
        self.vehicle
            .wait_until(3.0, |t| {
                t.heartbeat_at.is_some_and(|h| h > fresh) && t.pos_m.is_some_and(|(_, at)| at > fresh)
            })
            .await;
        let t = self.vehicle.telemetry();
        let positioned = t.pos_m.is_some_and(|(_, at)| at > fresh);
        self.event(&format!(
            "autopilot link back: mode {:?}, armed {}, position {}",
            t.mode, t.armed, positioned
        ));
        let airborne = t.armed && t.pos_m.is_some_and(|(p, _)| -p[2] > 1.0);
        let mut ours = t.mode == Some(FlightMode::External) && t.armed;
        if !ours
            && airborne
            && positioned
            && t.mode == Some(FlightMode::Hold)
            && self.cfg.link.resume_after_loss
            && self.cfg.link.retake_after_failsafe
        {
            // The autopilot held on its own failsafe: stream again, then take control back.
            self.vehicle.link().set_setpoint(setpoint, self.vehicle.wall(1.0));
            self.event("vehicle held on its failsafe: retaking control");
            self.vouching(tokio::time::sleep(self.vehicle.wall(1.5))).await;
            // The switch can take several tries on a lossy link: the stream
            // must not lapse meanwhile, or PX4 fails safe again.
            let v = self.vehicle.clone();
            ours = self.vouching(v.ensure_mode(FlightMode::External, 3)).await.ok();
        }
        if ours && positioned && self.cfg.link.resume_after_loss {
            self.vehicle.link().set_setpoint(setpoint, self.vehicle.wall(1.0));
            self.event("resuming the survey");
            Ok(())
        } else {
            self.flying = false;
            Err(Stop::Failed(format!("link lost; on return the vehicle was in {:?}", t.mode)))
        }
    }

    /// Ends in a known safe state: return or land after a completed survey
    /// or a failsafe, hold (or return, on shutdown if so configured) when
    /// stopped early with control, and nothing at all when someone else has
    /// taken control. Then the setpoint stream stops.
    pub(super) async fn finish(&mut self, end: End) {
        self.flying = false;
        let t = self.vehicle.telemetry();
        let airborne = t.armed && t.pos_m.is_some_and(|(p, _)| -p[2] > 0.5);
        let ours = t.mode == Some(FlightMode::External);
        let action = match end {
            _ if !airborne => None,
            End::NotOurs => None,
            End::Completed => Some(match self.cfg.survey.finish {
                Finish::Rtl => FlightMode::Rtl,
                Finish::Land => FlightMode::Land,
            }),
            End::Return => Some(FlightMode::Rtl),
            End::Shutdown if self.cfg.survey.on_shutdown == ShutdownAction::Rtl => Some(FlightMode::Rtl),
            End::Shutdown | End::Hold => ours.then_some(FlightMode::Hold),
        };
        if let Some(mode) = action {
            if mode == FlightMode::Rtl && end == End::Return {
                // Hold first (stop where we are), then return.
                let _ = self.vehicle.set_mode(FlightMode::Hold).await;
            }
            let mut r = self.vehicle.ensure_mode(mode, 5).await;
            if !r.ok() && mode == FlightMode::Rtl {
                self.event(&format!("return to launch not confirmed ({r:?}): landing instead"));
                r = self.vehicle.ensure_mode(FlightMode::Land, 5).await;
            }
            self.event(&format!("{mode:?}: {r:?}"));
        }
        self.vehicle.link().set_setpoint(None, Duration::ZERO);
        if matches!(action, Some(FlightMode::Rtl | FlightMode::Land)) && end != End::Shutdown {
            let down = self.vehicle.wait_until(300.0, |t| !t.armed).await;
            self.event(if down { "landed and disarmed" } else { "still armed after 300 s" });
        }
    }
}

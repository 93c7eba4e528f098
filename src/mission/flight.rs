//! Flying the survey: take-off per flavour, rejoining after a restart, the
//! step loop (fly to the cell, sample after arrival, update, decide, log),
//! and command retries.

use super::config::SensorKind;
use super::fleet::SharedObservation;
use super::grid_map::GridMap;
use super::survey::{ObservationError, Survey};
use super::{Mission, StepReport, Stop};
use crate::grid::Cell;
use crate::link::Flavor;
use crate::mission::flightlog::LogRecord;
use crate::sensor::Reading;
use crate::vehicle::{CommandOutcome, FlightMode, Vehicle};
use tokio::time::Instant;

impl Mission<'_> {
    /// After a restart: airborne, take control back from where the vehicle
    /// is; on the ground, take off again.
    pub(super) async fn rejoin(&mut self, flavor: Flavor, map: &GridMap, start: Cell) -> Result<(), Stop> {
        let t = self.vehicle.telemetry();
        let airborne = t.armed && t.pos_m.is_some_and(|(p, _)| -p[2] > 1.0);
        if !airborne {
            return self.takeoff(flavor, map, start).await;
        }
        let p = t.pos_m.map_or([0.0; 3], |p| p.0);
        let here = crate::link::Setpoint { north_m: p[0] as f32, east_m: p[1] as f32, down_m: p[2] as f32 };
        self.vehicle.link().set_setpoint(Some(here), self.vehicle.wall(1.0));
        self.pause(1.5).await?;
        let r = self.vehicle.ensure_mode(FlightMode::External, 5).await;
        if !r.ok() {
            return Err(Stop::Failed(format!("cannot retake control after restart: {r:?}")));
        }
        self.event("control retaken after restart");
        self.flying = true;
        self.airborne_at.get_or_insert(Instant::now());
        self.refusals.track.moving(self.t_s());
        Ok(())
    }

    pub(super) async fn survey_loop(
        &mut self,
        map: &GridMap,
        first: Cell,
        survey: &mut Survey,
        on_step: &mut impl FnMut(&StepReport),
    ) -> Result<(), Stop> {
        let cfg = self.cfg;
        let map = *map;
        let mut cell = first;
        if let Some(f) = &self.fleet {
            f.claim(cell).await;
        }
        loop {
            let mut silent = 0;
            let mut yields = 0;
            let (reading, pos) = loop {
                match self.goto(&map, cell).await {
                    Ok(()) => {}
                    Err(Stop::Retry) => continue,
                    Err(e) => return Err(e),
                }
                if self.fleet_yield(survey, &mut cell, &mut yields).await? {
                    continue;
                }
                // A member ended the survey while this one flew: no more samples.
                if let Some((peer, end)) = self.fleet.as_ref().and_then(|f| f.peer_end()) {
                    survey.end_by_fleet(end);
                    self.event(&format!("fleet: drone {peer} ended ({}); the survey ends", end.reason()));
                    return Ok(());
                }
                match self.sample().await {
                    Ok(got) => {
                        self.refusals.track.observed();
                        break got;
                    }
                    // The link dropped while sampling: the reading is discarded, never invented.
                    Err(Stop::Retry) => continue,
                    Err(Stop::SensorSilent) if silent < self.silence_retries() => {
                        silent += 1;
                        self.event(&format!(
                            "sensor silent at cell ({}, {}): holding, retry {silent} (link loss {:.0}%)",
                            cell.i,
                            cell.j,
                            100.0 * self.vehicle.link().status().loss_fraction
                        ));
                    }
                    Err(e) => return Err(e),
                }
            };
            let compute = std::time::Instant::now();
            let obs = survey
                .observe(cell, reading.hits)
                .map_err(|e: ObservationError| Stop::Failed(e.to_string()))?;
            if obs.clipped {
                self.event(&format!("reading {} clipped to {} hits", reading.hits, obs.hits));
            }
            let step = survey.taken() - 1;
            // Waiting for the fleet's turn order is not compute time.
            let mut waited = std::time::Duration::ZERO;
            if let Some(f) = &self.fleet {
                let me = cfg.fleet.as_ref().map_or(0, |f| f.system_id);
                let shared = SharedObservation {
                    origin: me,
                    seq: step as u32,
                    cell: [cell.i, cell.j],
                    hits: obs.hits,
                    hits_raw: reading.hits,
                    pos_m: pos,
                    t_s: self.t_s(),
                };
                let paused = std::time::Instant::now();
                f.publish(shared.quantised()).await;
                self.fleet_turn(survey, step).await?;
                waited = paused.elapsed();
            }
            let budget_s = cfg.survey.stop.max_flight_s;
            if cfg.survey.stop.enabled && budget_s > 0.0 && !survey.done() && self.flight_s() >= budget_s {
                survey.end_on_time();
            }
            let (action, blocked) = self.fleet_decide(survey, cell).await?;
            let compute_us = compute.elapsed().saturating_sub(waited).as_secs_f64() * 1e6;
            let rec = LogRecord::Observation {
                t_s: self.t_s(),
                step,
                cell: [cell.i, cell.j],
                pos_m: pos,
                hits: obs.hits,
                hits_raw: reading.hits,
                entropy: obs.entropy,
                map: obs.map,
                action,
                compute_us,
                blocked: blocked.iter().map(|c| [c.i, c.j]).collect(),
            };
            if let Some(log) = &mut self.log {
                log.append(&rec).map_err(|e| Stop::Failed(e.to_string()))?;
            }
            let est_ne = map.cell_ne_m(Cell::new(obs.map.i, obs.map.j));
            self.telemeter(crate::telemetry::estimate(
                step,
                obs.hits,
                obs.entropy,
                &obs.map,
                est_ne[0],
                est_ne[1],
            ));
            self.send_map(survey, cell, obs.hits, step);
            on_step(&StepReport {
                step,
                cell: [cell.i, cell.j],
                hits: obs.hits,
                entropy: obs.entropy,
                map: (obs.map.i, obs.map.j, obs.map.flux, obs.map.p),
                action,
                compute_us,
            });
            let Some(action) = action else {
                let a = survey.answer();
                self.event(&format!(
                    "survey ended ({}): the source within {} m of cell ({:.2}, {:.2}) p={:.3}; cell ({}, {}) p={:.3}, 90% region {} cells",
                    survey.end_reason(),
                    cfg.survey.stop.radius_m,
                    a.position_ij[0],
                    a.position_ij[1],
                    a.position_p,
                    a.cell[0],
                    a.cell[1],
                    a.cell_p,
                    a.region_90.len()
                ));
                return Ok(());
            };
            if let Some(why) = self.battery_low() {
                self.event(&format!("{why}: sample logged, returning to launch"));
                return Err(Stop::Return(format!("{why} below the return threshold")));
            }
            cell = cell
                .step(action, cfg.model.grid_size)
                .ok_or_else(|| Stop::Failed("policy left the grid".into()))?;
        }
    }

    /// Silent sampling windows tolerated at one cell: the configured
    /// retries, and more while the link's measured loss explains missing
    /// MAVLink readings (a lossy radio is not a dead sensor).
    /// The live map of `survey` after the observation `step` at `drone`
    /// (`hits`), to both links, within the map's budget (docs/telemetry.md).
    pub(super) fn send_map(&mut self, survey: &Survey, drone: Cell, hits: usize, step: usize) {
        let update = self.map_update(survey, [drone.i, drone.j], hits as u32, step as u32, false);
        let payloads = self.live_map.update(self.t_s(), &update);
        // An update the budget thinned sends nothing.
        if !payloads.is_empty() {
            self.telemeter(payloads.into_iter().map(map_frame).collect());
        }
    }

    /// The map of `survey` as the drone at `drone` saw it.
    pub(super) fn map_update(
        &self,
        survey: &Survey,
        drone: [usize; 2],
        hits: u32,
        step: u32,
        ended: bool,
    ) -> crate::livemap::MapUpdate {
        let (belief, answer) = (survey.belief(), survey.answer());
        let n = belief.grid_size();
        let cells = belief.marginal_cell();
        crate::livemap::MapUpdate {
            step,
            n,
            radius_95_cells: crate::livemap::radius_95_cells(&cells, n, answer.position_ij),
            cells,
            drone,
            hits,
            estimate_ij: answer.position_ij,
            cell_m: self.cfg.survey.cell_m,
            ended,
        }
    }

    fn silence_retries(&self) -> usize {
        let s = &self.cfg.sensor;
        if s.kind != SensorKind::Mavlink {
            return s.retries;
        }
        // Readings that can arrive in one window, which runs from just
        // before one interval after arrival to the interval plus the grace.
        let per_window = ((s.grace_s + 0.02 * s.sample_s) / s.sample_s).floor().max(1.0);
        retries_under_loss(s.retries, self.vehicle.link().status().loss_fraction, per_window)
    }

    /// Switches to the companion-controlled mode and climbs to survey altitude
    /// above the start cell.
    pub(super) async fn takeoff(&mut self, flavor: Flavor, map: &GridMap, start: Cell) -> Result<(), Stop> {
        let link = self.vehicle.link().clone();
        let sp = map.setpoint(start);
        // PX4 needs the stream before OFFBOARD; ArduPilot ignores NAV_TAKEOFF
        // while position targets stream (the copter stays on the ground and
        // disarms), so it gets none until the climb is done.
        let stream_first = flavor == Flavor::Px4;
        link.set_setpoint(stream_first.then_some(sp), self.vehicle.wall(1.0));
        match flavor {
            Flavor::Px4 => {
                // PX4 accepts OFFBOARD only once the stream has run for a while.
                self.pause(1.5).await?;
                self.retry(
                    "switch to OFFBOARD",
                    10,
                    |v| async move { v.set_mode(FlightMode::External).await },
                )
                .await?;
                self.retry("arm", 5, |v| async move { v.arm().await }).await?;
            }
            Flavor::Ardupilot | Flavor::Other => {
                // ArduPilot: GUIDED again before each arming attempt.
                self.retry("arm in GUIDED", 8, |v| async move {
                    let mode = v.set_mode(FlightMode::External).await;
                    if !mode.ok() {
                        return mode;
                    }
                    v.arm().await
                })
                .await?;
                let alt = map.altitude_m;
                // ArduPilot fails a NAV_TAKEOFF once the climb has begun: a
                // resend after a lost ACK is answered FAILED while climbing.
                self.retry("take off", 3, |v| async move {
                    let r = v.takeoff(alt).await;
                    let t = v.telemetry();
                    let climbing = t.pos_m.is_some_and(|(p, _)| -p[2] > 0.3)
                        || matches!(t.landed, crate::link::Landed::Takeoff | crate::link::Landed::InAir);
                    if !r.ok() && t.armed && climbing { CommandOutcome::Accepted } else { r }
                })
                .await?;
            }
        }
        // The failsafes watch the mode only once telemetry shows it ours.
        let ours = self.wait(5.0, |t| t.armed && t.mode == Some(FlightMode::External)).await?;
        if !ours {
            return Err(Stop::Failed("armed, but the vehicle did not report OFFBOARD/GUIDED".into()));
        }
        self.event("armed; climbing to survey altitude");
        self.flying = true;
        self.airborne_at.get_or_insert(Instant::now());
        self.refusals.track.moving(self.t_s());
        let alt = map.altitude_m;
        let climbed = self.wait(60.0, |t| t.pos_m.is_some_and(|(p, _)| -p[2] > alt - 1.0)).await?;
        if !climbed {
            return Err(Stop::Failed("did not reach survey altitude".into()));
        }
        if !stream_first {
            link.set_setpoint(Some(sp), self.vehicle.wall(1.0));
            self.event("at survey altitude; streaming position targets");
        }
        Ok(())
    }

    pub(super) async fn retry<F, Fut>(&mut self, what: &str, tries: usize, op: F) -> Result<(), Stop>
    where
        F: Fn(Vehicle) -> Fut,
        Fut: std::future::Future<Output = CommandOutcome>,
    {
        let mut last = CommandOutcome::NotSent;
        for attempt in 0..tries {
            last = self.vouching(op(self.vehicle.clone())).await;
            if last.ok() {
                return Ok(());
            }
            tracing::info!(what, attempt, ?last, "retrying");
            self.pause(1.0).await?;
        }
        Err(Stop::Failed(format!("{what}: {last:?}")))
    }

    /// Flies to `cell` and waits until within the acceptance radius and slow.
    pub(super) async fn goto(&mut self, map: &GridMap, cell: Cell) -> Result<(), Stop> {
        let sp = map.setpoint(cell);
        self.vehicle.link().set_setpoint(Some(sp), self.vehicle.wall(1.0));
        let radius = self.cfg.survey.acceptance_radius_m;
        let settle = self.cfg.survey.settle_speed_m_s;
        let target = [f64::from(sp.north_m), f64::from(sp.east_m), f64::from(sp.down_m)];
        let there = move |t: &crate::vehicle::Telemetry| {
            t.pos_m.is_some_and(|(p, _)| {
                (p[0] - target[0]).hypot(p[1] - target[1]) < radius
                    && (p[2] - target[2]).abs() < 1.0
                    && t.vel_m_s[0].hypot(t.vel_m_s[1]) < settle
            })
        };
        // Holding at the cell for its reading (a silent window) is still the
        // same hover; anything else is a move.
        let holding =
            self.refusals.track.awaiting_observation_at((cell.i, cell.j)) && there(&self.vehicle.telemetry());
        if !holding {
            self.refusals.track.moving(self.t_s());
        }
        let arrived = self.wait(self.cfg.survey.move_timeout_s, there).await?;
        if !arrived {
            return Err(Stop::Failed(format!("cell ({}, {}) not reached", cell.i, cell.j)));
        }
        self.refusals.track.hover(self.t_s(), (cell.i, cell.j));
        Ok(())
    }

    /// The first reading taken in this hover (see `readings`), waiting at
    /// most a sampling interval and the grace period.
    pub(super) async fn sample(&mut self) -> Result<(Reading, [f64; 3]), Stop> {
        let dt = self.cfg.sensor.sample_s;
        let arrived = Instant::now();
        let limit = self.vehicle.wall(dt + self.cfg.sensor.grace_s);
        loop {
            self.alive();
            if self.guard().await? {
                // Control was lost and regained: sample again from the cell.
                return Err(Stop::Retry);
            }
            let left = (arrived + limit).saturating_duration_since(Instant::now());
            let slice = left.min(self.vehicle.wall(0.2));
            let got = tokio::select! {
                _ = self.cancel.cancelled() => return Err(Stop::Cancelled),
                r = tokio::time::timeout(slice, self.readings.recv()) => r,
            };
            match got {
                Ok(Some(r)) if self.take(&r) => {
                    let pos = self.vehicle.telemetry().pos_m.map_or([f64::NAN; 3], |p| p.0);
                    return Ok((r, pos));
                }
                Ok(Some(_)) => {}
                Ok(None) => return Err(Stop::Failed("sensor stopped".into())),
                Err(_) if left.is_zero() => {
                    // Any frame counts, as in the link watchdog: on a lossy
                    // link two heartbeats in a row go missing often, a
                    // second of 10 Hz telemetry does not.
                    let heard_age_s =
                        self.vehicle.telemetry().heard_at.map_or(f64::INFINITY, |t| self.vehicle.since_s(t));
                    if self.flying && heard_age_s > 1.0 {
                        // Silence on a silent link is the link's failure, not the sensor's.
                        self.link_lost().await?;
                        return Err(Stop::Retry);
                    }
                    return Err(Stop::SensorSilent);
                }
                Err(_) => {}
            }
        }
    }
}

/// Retries enough that losing every reading of `retries + 1` windows of
/// `per_window` readings, each frame lost with chance `loss`, has a chance
/// below 1e-4; never fewer than `configured`, at most ten more.
fn retries_under_loss(configured: usize, loss: f64, per_window: f64) -> usize {
    if !(loss > 0.0 && loss < 1.0) {
        return configured;
    }
    let windows = (1e-4_f64.ln() / (per_window * loss.ln())).ceil();
    (windows as usize).saturating_sub(1).clamp(configured, configured + 10)
}

/// One live-map chunk as the TUNNEL the links frame.
pub(super) fn map_frame(payload: Vec<u8>) -> crate::link::Outbound {
    crate::link::Outbound::Tunnel {
        payload_type: crate::livemap::PAYLOAD_TYPE,
        payload: std::sync::Arc::new(payload),
    }
}

#[cfg(test)]
mod tests {
    use super::retries_under_loss;

    #[test]
    fn retries_grow_with_the_links_loss() {
        // A clean link keeps the configured retries.
        assert_eq!(retries_under_loss(2, 0.0, 2.0), 2);
        assert_eq!(retries_under_loss(2, 0.05, 2.0), 2);
        // 40% loss, two readings a window: 6 windows, since
        // 0.4^12 = 1.7e-5 < 1e-4 < 0.4^10 = 1.0e-4.
        assert_eq!(retries_under_loss(2, 0.4, 2.0), 5);
        // Bounded, and never below what was configured.
        assert_eq!(retries_under_loss(2, 0.99, 1.0), 12);
        assert_eq!(retries_under_loss(7, 0.4, 2.0), 7);
        assert_eq!(retries_under_loss(2, f64::NAN, 2.0), 2);
    }
}

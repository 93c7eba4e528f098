//! The mission's side of the fleet: folding the peers' observations in
//! (each one logged with its origin), the turn order, the cell claims and
//! the hand-over at the end.

use crate::grid::{Action, Cell};
use crate::mission::flightlog::LogRecord;
use crate::mission::survey::Survey;
use crate::mission::{Mission, Stop};

impl Mission<'_> {
    /// Folds the peers' observations received so far into `survey`, logs
    /// each, and logs what the fleet link noted.
    pub(in crate::mission) fn merge_peers(&mut self, survey: &mut Survey) -> Result<(), Stop> {
        let Some(f) = &self.fleet else { return Ok(()) };
        let (inbox, notes) = (f.take_inbox(), f.take_notes());
        for o in inbox {
            match survey.merge(&o) {
                Ok(true) => {
                    let rec = LogRecord::Peer { t_s: self.t_s(), observation: o };
                    if let Some(log) = &mut self.log {
                        log.append(&rec).map_err(|e| Stop::Failed(e.to_string()))?;
                    }
                }
                Ok(false) => {}
                Err(e) => {
                    self.event(&format!("fleet: observation {} of drone {} refused: {e}", o.seq, o.origin))
                }
            }
        }
        for n in notes {
            self.event(&n);
        }
        Ok(())
    }

    /// Before deciding the move after observation `seq`: waits (bounded)
    /// for the members with lower system ids to decide theirs, folding in
    /// what arrives, and ends the survey if a member's belief is sure.
    pub(in crate::mission) async fn fleet_turn(
        &mut self,
        survey: &mut Survey,
        seq: usize,
    ) -> Result<(), Stop> {
        let Some(turn_s) = self.cfg.fleet.as_ref().map(|f| f.turn_wait_s) else { return Ok(()) };
        let waited = tokio::time::Instant::now();
        loop {
            self.merge_peers(survey)?;
            let Some(f) = &self.fleet else { return Ok(()) };
            if let Some((peer, end)) = f.peer_end() {
                if !survey.done() {
                    self.event(&format!("fleet: drone {peer} ended ({}); the survey ends", end.reason()));
                }
                survey.end_by_fleet(end);
                return Ok(());
            }
            if !f.waiting_on_lower(seq) || self.vehicle.since_s(waited) >= turn_s {
                return Ok(());
            }
            self.wait(0.05, |_| false).await?;
        }
    }

    /// The next action from `cell`, avoiding the cells the other members
    /// hold or fly to (returned, for the log), and the claim of the cell
    /// it leads to.
    pub(in crate::mission) async fn fleet_decide(
        &mut self,
        survey: &mut Survey,
        cell: Cell,
    ) -> Result<(Option<Action>, Vec<Cell>), Stop> {
        let blocked = self.fleet.as_ref().map(|f| f.blocked()).unwrap_or_default();
        self.deciding();
        let action = survey.decide_avoiding(cell, &blocked).map_err(|e| Stop::Failed(e.to_string()))?;
        if let (Some(f), Some(a)) = (&self.fleet, action) {
            let next = cell.step(a, self.cfg.model.grid_size).unwrap_or(cell);
            f.claim(next).await;
        }
        Ok((action, blocked))
    }

    /// On arrival at `cell`: if a member with a lower system id claims it
    /// too, moves on to another cell (true) instead of sampling; `yields`
    /// bounds how often in a row.
    pub(in crate::mission) async fn fleet_yield(
        &mut self,
        survey: &mut Survey,
        cell: &mut Cell,
        yields: &mut usize,
    ) -> Result<bool, Stop> {
        let Some(peer) = self.fleet.as_ref().and_then(|f| f.conflict(*cell)) else { return Ok(false) };
        if *yields >= 3 || survey.done() {
            return Ok(false);
        }
        *yields += 1;
        let Some(a) = self.fleet_decide(survey, *cell).await?.0 else { return Ok(false) };
        if a == Action::Stay {
            return Ok(false);
        }
        self.event(&format!("fleet: cell ({}, {}) is drone {peer}'s; moving on", cell.i, cell.j));
        *cell = cell.step(a, self.cfg.model.grid_size).unwrap_or(*cell);
        Ok(true)
    }

    /// At the end of the survey: tells the fleet, and when the survey ran
    /// to its end waits (at most `sync_s`) until every live member holds
    /// the same observations, folding in the last ones.
    pub(in crate::mission) async fn fleet_sync(&mut self, survey: &mut Survey, completed: bool) {
        let Some(f) = &self.fleet else { return };
        f.finish(survey.end().filter(|_| completed)).await;
        let sync_s = self.cfg.fleet.as_ref().map_or(0.0, |f| f.sync_s);
        let started = tokio::time::Instant::now();
        // Only a survey that ran to its end waits for the others.
        if !completed {
            let _ = self.merge_peers(survey);
            return;
        }
        loop {
            if self.merge_peers(survey).is_err() {
                break;
            }
            let synced = self.fleet.as_ref().is_none_or(|f| f.synced());
            if synced || self.vehicle.since_s(started) >= sync_s {
                let n = survey.observations();
                self.event(&format!(
                    "fleet: {} with {n} observations",
                    if synced { "beliefs agree" } else { "not every member answered" }
                ));
                break;
            }
            if self.wait(0.1, |_| false).await.is_err() {
                break;
            }
        }
        let _ = self.merge_peers(survey);
    }
}

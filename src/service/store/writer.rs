//! The writer thread: gathers the commands that arrive within the commit
//! interval into one group, has the backend commit its writes in one
//! transaction, and answers each command with the outcome: one fsync for
//! all of them.

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::time::{Duration, Instant};

use super::backend::{Backend, Fenced, Op};
use super::health::Health;
use super::{Ack, Cmd, MAX_GROUP, MAX_GROUP_BYTES, Msg, StoreError};

/// The writer thread: group commit until stopped.
/// `live`: the sessions with a record (kept in memory, so that an append
/// needs no look-up in the database). `health`: each commit's outcome.
pub(super) fn writer(
    mut backend: Box<dyn Backend>,
    rx: mpsc::Receiver<Msg>,
    interval: Duration,
    mut live: HashSet<String>,
    health: Arc<Health>,
) {
    // Sessions (and the fence their writer holds) with a batch that failed
    // to commit, or was fenced off: a session taken over again by this node
    // writes under a new fence.
    let mut failed: HashSet<(String, u64)> = HashSet::new();
    let mut stop = false;
    while !stop {
        let first = match rx.recv() {
            Ok(Msg::Cmd(c, a)) => (c, a),
            Ok(Msg::Stop) | Err(_) => break,
        };
        let group;
        (group, stop) = gather(&rx, first, interval);
        // Batches of a session whose earlier batch failed are refused, not
        // logged: the log must not have a gap.
        let refused: Vec<bool> = group
            .iter()
            .map(|(c, _)| {
                // Nothing failed is the common case: no key made for nothing.
                !failed.is_empty()
                    && c.session()
                        .is_some_and(|(id, f)| failed.contains(&(id.to_string(), f)))
            })
            .collect();
        let (result, fenced) =
            match commit_checked(&mut *backend, &group, &refused, &mut live, &health) {
                Ok(fenced) => (Ok(()), fenced),
                Err(e) => (Err(e), Fenced::new()),
            };
        for (c, _) in &group {
            let Some((id, fence)) = c.session() else {
                continue;
            };
            if result.is_err() || fenced.contains(id) {
                failed.insert((id.to_string(), fence));
            } else if matches!(c, Cmd::Delete { .. }) && !failed.is_empty() {
                failed.remove(&(id.to_string(), fence));
            }
        }
        for ((cmd, ack), refused) in group.into_iter().zip(refused) {
            if let Some(ack) = ack {
                let _ = ack.send(if refused {
                    Err(StoreError::EarlierBatchFailed)
                } else if cmd.session().is_some_and(|(id, _)| fenced.contains(id)) {
                    Err(StoreError::Fenced)
                } else {
                    result.clone()
                });
            }
        }
    }
    tracing::info!("store closed");
}

/// `first` and the commands that arrive within `interval` after it (up to
/// the group limits); and whether the store is to stop after them.
fn gather(
    rx: &mpsc::Receiver<Msg>,
    first: (Cmd, Option<Ack>),
    interval: Duration,
) -> (Vec<(Cmd, Option<Ack>)>, bool) {
    let mut bytes = first.0.size();
    let mut group = vec![first];
    let deadline = Instant::now() + interval;
    while group.len() < MAX_GROUP && bytes < MAX_GROUP_BYTES {
        let next = match rx.try_recv() {
            Ok(m) => Ok(m),
            Err(TryRecvError::Disconnected) => Err(true),
            Err(TryRecvError::Empty) => {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                rx.recv_timeout(deadline - now)
                    .map_err(|e| e == RecvTimeoutError::Disconnected)
            }
        };
        match next {
            Ok(Msg::Cmd(c, a)) => {
                bytes += c.size();
                group.push((c, a));
            }
            Ok(Msg::Stop) | Err(true) => return (group, true),
            Err(false) => break,
        }
    }
    (group, false)
}

/// The writes of `group` (those not `refused`, and no log write for a
/// session without a record), `live` updated as they go.
fn ops<'a>(
    group: &'a [(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
) -> Vec<Op<'a>> {
    let mut ops = Vec::with_capacity(group.len());
    for ((cmd, _), &refused) in group.iter().zip(refused) {
        if refused {
            continue;
        }
        match cmd {
            Cmd::Create { id, record } => {
                live.insert(id.clone());
                ops.push(Op::Create { id, record });
            }
            Cmd::Append {
                id,
                fence,
                seq,
                batch,
            } if live.contains(id) => {
                ops.push(Op::Append {
                    id,
                    fence: *fence,
                    seq: *seq,
                    batch,
                });
            }
            Cmd::Snapshot {
                id,
                fence,
                seq,
                snapshot,
            } if live.contains(id) => {
                ops.push(Op::Snapshot {
                    id,
                    fence: *fence,
                    seq: *seq,
                    snapshot,
                });
            }
            Cmd::Delete { id, fence } => {
                live.remove(id);
                ops.push(Op::Delete { id, fence: *fence });
            }
            Cmd::Adopt { id } => {
                live.insert(id.clone());
            }
            Cmd::Append { .. } | Cmd::Snapshot { .. } | Cmd::Barrier => {}
        }
    }
    ops
}

/// Commits the writes of `group` in one transaction, its outcome recorded
/// in `health`: the sessions whose writes were fenced off.
fn commit_checked(
    backend: &mut dyn Backend,
    group: &[(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
    health: &Health,
) -> Result<Fenced, StoreError> {
    let ops = ops(group, refused, live);
    let error = match backend.commit(&ops) {
        Ok(fenced) => {
            health.committed();
            for id in &fenced {
                // Its record may still be there: the new owner's.
                live.insert(id.clone());
            }
            return Ok(fenced);
        }
        Err(e) => StoreError::Commit(Arc::new(e)),
    };
    // What the failed transaction did to `live` is undone from the database.
    if let Ok(ids) = backend.live_ids() {
        *live = ids;
    }
    let reason = crate::service::report::chain(&error);
    tracing::error!(error = %reason, commands = group.len(), "store commit failed");
    health.failed(reason.strip_prefix("store commit: ").unwrap_or(&reason));
    Err(error)
}

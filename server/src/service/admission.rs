//! Admission in front of the planner pool: every RPC that runs on the pool
//! (PlanDeposition, GetMarsGap, CheckNavigability, RegisterStone) takes a
//! [`Permit`] first, and cheap RPCs (health, Get*, List*, CreateSite,
//! UpdateStructure, ReportPlacement) never do, so they never wait behind
//! planning.
//!
//! - At most `max_running` jobs hold a permit at once; the rest wait.
//! - The waiting requests are queued per client (its `x-cairn-client`
//!   metadata, else its `authorization` token, else its address) and
//!   served round robin across clients, first come first served within
//!   one: a robot's burst of eight plans cannot starve another robot's
//!   one.
//! - At most `max_queued` wait. A request that finds the queue full, or
//!   that could not finish before its deadline by the estimate (its wait,
//!   the most requests round robin can serve before it plus one, times
//!   the recent mean job time over `max_running`; then its run, the mean
//!   plus two standard deviations), is
//!   refused at once with RESOURCE_EXHAUSTED and a
//!   `grpc-retry-pushback-ms` trailer saying when to retry (the estimated
//!   wait). Round robin serves a light client before a heavy client's
//!   backlog, so the light client's estimate counts only its place in the
//!   rotation, and a heavy client's backlog cannot get a light client
//!   refused.
//! - One client may have at most `max_per_client` jobs running or
//!   waiting; more are refused at once (RESOURCE_EXHAUSTED naming
//!   `--max-per-client`), so that one client's burst cannot fill the queue
//!   the others need.
//! - A queued request whose client goes away (tonic drops its future) or
//!   whose deadline passes leaves the queue and costs nothing; one whose
//!   turn comes too close to its deadline to finish (the mean job time
//!   plus two standard deviations) leaves with DEADLINE_EXCEEDED instead
//!   of starting a job the deadline would cut off.

use crate::error::ServiceError;
use crate::metrics as m;
use metrics::{counter, gauge, histogram};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

/// The recent mean job time weighs each finished job this much.
const EWMA_WEIGHT: f64 = 0.2;

/// Fewest milliseconds a refused client is told to wait before retrying.
const MIN_PUSHBACK_MS: u64 = 50;

/// Counters of what admission did, for tests and metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdmissionStats {
    /// Permits granted (at once or after waiting).
    pub admitted: u64,
    /// Refused: the queue was full.
    pub refused_full: u64,
    /// Refused: it could not start before its deadline.
    pub refused_deadline: u64,
    /// Refused: its client had `max_per_client` jobs running or waiting.
    pub refused_per_client: u64,
    /// Left the queue without running (client gone or deadline passed).
    pub abandoned: u64,
    /// Left the queue with DEADLINE_EXCEEDED when its turn came, too
    /// close to its deadline to finish (the mean job time plus two
    /// standard deviations).
    pub shed: u64,
    /// Holding a permit now.
    pub running: usize,
    /// Waiting now.
    pub queued: usize,
}

struct Waiter {
    id: u64,
    client: String,
    tx: oneshot::Sender<Result<Permit, ServiceError>>,
    queued_at: Instant,
    deadline: Option<Instant>,
}

#[derive(Default)]
struct State {
    running: usize,
    queued: usize,
    next_id: u64,
    /// Per client, its waiters in arrival order.
    queues: HashMap<String, VecDeque<Waiter>>,
    /// Clients with waiters, in the order they are served next.
    ring: VecDeque<String>,
    /// Recent mean time a job holds its permit, s (`None` before the first
    /// finishes).
    mean_job_s: Option<f64>,
    /// Recent mean squared deviation from it, s^2.
    var_job_s2: f64,
    /// Per client, its jobs running now.
    running_of: HashMap<String, usize>,
    stats: AdmissionStats,
}

impl State {
    /// One of `client`'s jobs starts running.
    fn start(&mut self, client: &str) {
        self.running += 1;
        *self.running_of.entry(client.to_string()).or_default() += 1;
    }

    /// One of `client`'s running jobs ended.
    fn leave(&mut self, client: &str) {
        self.running -= 1;
        if let Some(n) = self.running_of.get_mut(client) {
            *n -= 1;
            if *n == 0 {
                self.running_of.remove(client);
            }
        }
    }

    /// The next waiter, round robin across clients.
    fn pop_next(&mut self) -> Option<Waiter> {
        while let Some(client) = self.ring.pop_front() {
            let Some(q) = self.queues.get_mut(&client) else { continue };
            let Some(w) = q.pop_front() else {
                self.queues.remove(&client);
                continue;
            };
            if q.is_empty() {
                self.queues.remove(&client);
            } else {
                self.ring.push_back(client);
            }
            self.queued -= 1;
            return Some(w);
        }
        None
    }

    /// At most how many jobs round robin serves before a new one of
    /// `client`: the client's own `mine`, and one per round from every
    /// other client waiting now, for `mine + 1` rounds (requests those
    /// clients send later can still go first, so their queues now are not
    /// the bound). A light client's place counts one round; a heavy
    /// client's, its whole backlog of rounds.
    fn ahead_of(&self, client: &str) -> usize {
        let mine = self.queues.get(client).map_or(0, VecDeque::len);
        let others = self.queues.iter().filter(|(c, q)| c.as_str() != client && !q.is_empty()).count();
        mine + (mine + 1) * others
    }

    /// Takes waiter `id` of `client` out of the queue; false when it is no
    /// longer there (it was served).
    fn remove(&mut self, client: &str, id: u64) -> bool {
        let Some(q) = self.queues.get_mut(client) else { return false };
        let Some(i) = q.iter().position(|w| w.id == id) else { return false };
        q.remove(i);
        if q.is_empty() {
            self.queues.remove(client);
            self.ring.retain(|c| c != client);
        }
        self.queued -= 1;
        true
    }
}

/// The admission stage; see the module docs.
pub struct Admission {
    max_running: usize,
    max_queued: usize,
    /// Jobs one client may have running or waiting; 0: no limit.
    max_per_client: usize,
    state: Mutex<State>,
}

impl std::fmt::Debug for Admission {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Admission").field("max_running", &self.max_running).field("max_queued", &self.max_queued).finish()
    }
}

/// Leave to run one pool job; dropping it lets the next waiter in.
#[must_use]
pub struct Permit {
    admission: Arc<Admission>,
    client: String,
    since: Instant,
    armed: bool,
}

impl Drop for Permit {
    fn drop(&mut self) {
        if self.armed {
            self.admission.release(&self.client, self.since.elapsed());
        }
    }
}

/// A queued request; dropping it (the client went away, the deadline
/// passed) takes it out of the queue.
struct Queued<'a> {
    admission: &'a Arc<Admission>,
    client: String,
    id: u64,
}

impl Drop for Queued<'_> {
    fn drop(&mut self) {
        let mut st = self.admission.lock();
        if st.remove(&self.client, self.id) {
            st.stats.abandoned += 1;
            counter!(m::ABANDONED).increment(1);
            gauge!(m::QUEUE_DEPTH).set(st.queued as f64);
        }
    }
}

impl Admission {
    /// At most `max_running` (at least 1) jobs at once, `max_queued`
    /// waiting, and `max_per_client` of one client running or waiting (0:
    /// no limit).
    pub fn new(max_running: usize, max_queued: usize, max_per_client: usize) -> Arc<Self> {
        Arc::new(Self { max_running: max_running.max(1), max_queued, max_per_client, state: Mutex::new(State::default()) })
    }

    /// Jobs run at once.
    pub fn max_running(&self) -> usize {
        self.max_running
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// What admission has done so far.
    pub fn stats(&self) -> AdmissionStats {
        let st = self.lock();
        AdmissionStats { running: st.running, queued: st.queued, ..st.stats }
    }

    /// The estimated wait of a request with `ahead` requests in front of
    /// it, and the time until it would finish (zero before any job has
    /// finished): the running jobs' remainder and the `ahead` jobs, at
    /// `max_running` at a time, at the mean job time; then its own, at the
    /// mean plus two standard deviations (a slow job should not overrun).
    fn estimate(&self, st: &State, ahead: usize) -> (Duration, Duration) {
        let wait = Duration::from_secs_f64(st.mean_job_s.unwrap_or(0.0) * (ahead + 1) as f64 / self.max_running as f64);
        (wait, wait + Self::run_estimate(st))
    }

    /// How long a job should take at most: the mean plus two standard
    /// deviations.
    fn run_estimate(st: &State) -> Duration {
        Duration::from_secs_f64(st.mean_job_s.unwrap_or(0.0) + 2.0 * st.var_job_s2.max(0.0).sqrt())
    }

    fn overloaded(&self, message: String, wait: Duration) -> ServiceError {
        ServiceError::Overloaded { message, retry_after_ms: (wait.as_millis() as u64).max(MIN_PUSHBACK_MS) }
    }

    /// A permit for `client`'s job, at once or after waiting its turn;
    /// refused at once when the queue is full or the job could not start
    /// before `deadline`; DEADLINE_EXCEEDED when the deadline passes while
    /// it waits.
    pub async fn admit(self: &Arc<Self>, client: &str, deadline: Option<Instant>) -> Result<Permit, ServiceError> {
        let (id, rx) = {
            let mut st = self.lock();
            let mine = st.running_of.get(client).copied().unwrap_or(0) + st.queues.get(client).map_or(0, VecDeque::len);
            if self.max_per_client > 0 && mine >= self.max_per_client {
                st.stats.refused_per_client += 1;
                counter!(m::REFUSED, "reason" => "per_client").increment(1);
                let wait = self.estimate(&st, st.ahead_of(client)).0;
                return Err(self.overloaded(
                    format!("this client already has {mine} planner requests running or queued, the most one client may (--max-per-client {})", self.max_per_client),
                    wait,
                ));
            }
            if st.running < self.max_running && st.queued == 0 {
                st.start(client);
                st.stats.admitted += 1;
                gauge!(m::RUNNING).set(st.running as f64);
                histogram!(m::QUEUE_WAIT).record(0.0);
                return Ok(Permit { admission: self.clone(), client: client.to_string(), since: Instant::now(), armed: true });
            }
            let ahead = st.ahead_of(client);
            let (wait, finish) = self.estimate(&st, ahead);
            if st.queued >= self.max_queued {
                st.stats.refused_full += 1;
                counter!(m::REFUSED, "reason" => "queue_full").increment(1);
                return Err(self.overloaded(format!("the planner is busy: {} requests are queued, the most it holds (--max-queued)", st.queued), wait));
            }
            if let Some(d) = deadline
                && Instant::now() + finish > d
            {
                st.stats.refused_deadline += 1;
                counter!(m::REFUSED, "reason" => "deadline").increment(1);
                return Err(self.overloaded(
                    format!(
                        "the planner is busy: {ahead} queued requests go first, and the estimated wait of {} ms and run of {} ms end after the request's deadline",
                        wait.as_millis(),
                        (finish - wait).as_millis()
                    ),
                    wait,
                ));
            }
            let (tx, rx) = oneshot::channel();
            let id = st.next_id;
            st.next_id += 1;
            let q = st.queues.entry(client.to_string()).or_default();
            let first = q.is_empty();
            q.push_back(Waiter { id, client: client.to_string(), tx, queued_at: Instant::now(), deadline });
            if first {
                st.ring.push_back(client.to_string());
            }
            st.queued += 1;
            gauge!(m::QUEUE_DEPTH).set(st.queued as f64);
            (id, rx)
        };
        let queued = Queued { admission: self, client: client.to_string(), id };
        let got = match deadline {
            Some(d) => tokio::time::timeout_at(d.into(), rx).await.map_err(|_| ServiceError::DeadlineExceeded)?,
            None => rx.await,
        };
        drop(queued);
        got.map_err(|_| ServiceError::Internal("admission dropped a waiter".into()))?
    }

    /// A job finished after holding its permit for `held`: the next
    /// waiters in.
    fn release(self: &Arc<Self>, client: &str, held: Duration) {
        let mut st = self.lock();
        st.leave(client);
        let s = held.as_secs_f64();
        histogram!(m::POOL_JOB).record(s);
        match st.mean_job_s {
            None => st.mean_job_s = Some(s),
            Some(m) => {
                let d = s - m;
                st.mean_job_s = Some(m + EWMA_WEIGHT * d);
                st.var_job_s2 = (1.0 - EWMA_WEIGHT) * (st.var_job_s2 + EWMA_WEIGHT * d * d);
            }
        }
        let run = Self::run_estimate(&st);
        while st.running < self.max_running {
            let Some(w) = st.pop_next() else { break };
            // Its turn came too late to finish before its deadline: it
            // leaves without running, rather than run and be cut off.
            if let Some(d) = w.deadline
                && Instant::now() + run > d
            {
                st.stats.shed += 1;
                counter!(m::SHED).increment(1);
                let _ = w.tx.send(Err(ServiceError::DeadlineExceeded));
                continue;
            }
            st.start(&w.client);
            let permit = Permit { admission: self.clone(), client: w.client.clone(), since: Instant::now(), armed: true };
            let waited = w.queued_at.elapsed().as_secs_f64();
            tracing::debug!(waited_ms = waited * 1e3, "admitted from the queue");
            match w.tx.send(Ok(permit)) {
                Ok(()) => {
                    st.stats.admitted += 1;
                    histogram!(m::QUEUE_WAIT).record(waited);
                }
                // Its client left between popping and sending: the permit
                // goes to the next one (disarmed, its drop does nothing).
                Err(p) => {
                    if let Ok(mut p) = p {
                        p.armed = false;
                    }
                    st.leave(&w.client);
                    st.stats.abandoned += 1;
                    counter!(m::ABANDONED).increment(1);
                }
            }
        }
        gauge!(m::RUNNING).set(st.running as f64);
        gauge!(m::QUEUE_DEPTH).set(st.queued as f64);
    }
}

/// Who a request comes from, for fair queueing: on a server with
/// `--auth-tokens`, its token's name (so that a client cannot dodge its
/// share by changing its metadata); else its `x-cairn-client` metadata,
/// else its `authorization` metadata, else its address.
pub fn client_of<T>(request: &tonic::Request<T>) -> String {
    if let Some(crate::auth::Authenticated(name)) = request.extensions().get() {
        return format!("user:{name}");
    }
    let md = request.metadata();
    if let Some(v) = md.get("x-cairn-client").and_then(|v| v.to_str().ok()).filter(|v| !v.is_empty()) {
        return format!("id:{v}");
    }
    if let Some(v) = md.get("authorization").and_then(|v| v.to_str().ok()).filter(|v| !v.is_empty()) {
        return format!("token:{v}");
    }
    request.remote_addr().map_or_else(|| "unknown".to_string(), |a| format!("addr:{a}"))
}

/// Who is recorded as having written what a request writes: its token's
/// name on a server with `--auth-tokens`; else its (unverified)
/// `x-cairn-client` metadata, at most 128 characters; else empty.
pub fn writer_of<T>(request: &tonic::Request<T>) -> String {
    if let Some(crate::auth::Authenticated(name)) = request.extensions().get() {
        return name.to_string();
    }
    let claimed = request.metadata().get("x-cairn-client").and_then(|v| v.to_str().ok()).unwrap_or_default();
    claimed.chars().take(128).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rt() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap()
    }

    /// With one job at a time, client A's burst of four and client B's
    /// one (queued after A's) are served A, B, A, A, A: B waits for one
    /// of A's jobs, not four.
    #[test]
    fn the_queue_is_round_robin_across_clients() {
        rt().block_on(async {
            let adm = Admission::new(1, 16, 0);
            let first = adm.admit("a", None).await.unwrap();
            let order = Arc::new(Mutex::new(Vec::new()));
            let mut tasks = Vec::new();
            for (k, client) in ["a", "a", "a", "a", "b"].into_iter().enumerate() {
                let (adm, order) = (adm.clone(), order.clone());
                tasks.push(tokio::spawn(async move {
                    let p = adm.admit(client, None).await.unwrap();
                    order.lock().unwrap().push(format!("{client}{k}"));
                    tokio::task::yield_now().await;
                    drop(p);
                }));
                // Let it queue before the next arrives.
                tokio::task::yield_now().await;
            }
            assert_eq!(adm.stats().queued, 5);
            drop(first);
            for t in tasks {
                t.await.unwrap();
            }
            assert_eq!(*order.lock().unwrap(), ["a0", "b4", "a1", "a2", "a3"]);
            let s = adm.stats();
            assert_eq!((s.admitted, s.running, s.queued, s.abandoned), (6, 0, 0, 0));
        });
    }

    /// A full queue refuses at once with a pushback; a request that
    /// cannot start before its deadline too; a queued one whose client
    /// leaves never runs and frees its place.
    #[test]
    fn full_queue_deadline_and_abandonment() {
        rt().block_on(async {
            let adm = Admission::new(1, 1, 0);
            let running = adm.admit("a", None).await.unwrap();
            let waiting = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("b", None).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 1);
            match adm.admit("c", None).await {
                Err(ServiceError::Overloaded { retry_after_ms, message }) => {
                    assert!(retry_after_ms >= MIN_PUSHBACK_MS && message.contains("queued"), "{message}");
                }
                other => panic!("a full queue must refuse: {:?}", other.map(|_| ())),
            }
            // The queued request's client goes away: it leaves the queue.
            waiting.abort();
            let _ = waiting.await;
            assert_eq!(adm.stats().queued, 0);
            assert_eq!(adm.stats().abandoned, 1);
            // Teach the estimate: a job of about 200 ms.
            drop(running);
            let p = adm.admit("a", None).await.unwrap();
            {
                let mut st = adm.lock();
                st.mean_job_s = Some(0.2);
            }
            // Queued behind one running job of ~200 ms, a 20 ms deadline
            // cannot be met: refused at once, not after 20 ms.
            let t0 = Instant::now();
            let e = adm.admit("d", Some(Instant::now() + Duration::from_millis(20))).await.map(|_| ());
            assert!(matches!(e, Err(ServiceError::Overloaded { .. })), "{e:?}");
            assert!(t0.elapsed() < Duration::from_millis(20));
            // A deadline the estimate allows but the job overruns: the
            // waiter leaves the queue with DEADLINE_EXCEEDED.
            {
                let mut st = adm.lock();
                st.mean_job_s = Some(0.001);
            }
            let e = adm.admit("d", Some(Instant::now() + Duration::from_millis(30))).await.map(|_| ());
            assert!(matches!(e, Err(ServiceError::DeadlineExceeded)), "{e:?}");
            let s = adm.stats();
            assert_eq!((s.refused_full, s.refused_deadline, s.abandoned, s.queued, s.running), (1, 1, 2, 0, 1));
            drop(p);
            assert_eq!(adm.stats().running, 0);
        });
    }

    /// The deadline check counts a request's place in the rotation: with
    /// client a's four jobs queued behind a running one (jobs of ~200 ms),
    /// client b's next is served second, so it can finish within 750 ms
    /// and is queued; a's fifth would wait for its four and cannot, so it
    /// is refused at once.
    #[test]
    fn a_heavy_clients_backlog_does_not_get_a_light_client_refused() {
        rt().block_on(async {
            let adm = Admission::new(1, 16, 0);
            let running = adm.admit("a", None).await.unwrap();
            adm.lock().mean_job_s = Some(0.2);
            let mut queued = Vec::new();
            for _ in 0..4 {
                let adm = adm.clone();
                queued.push(tokio::spawn(async move { adm.admit("a", None).await.map(drop) }));
                tokio::task::yield_now().await;
            }
            assert_eq!(adm.stats().queued, 4);
            assert_eq!(adm.lock().ahead_of("b"), 1);
            assert_eq!(adm.lock().ahead_of("a"), 4);
            let soon = || Some(Instant::now() + Duration::from_millis(750));
            match adm.admit("a", soon()).await.map(drop) {
                Err(ServiceError::Overloaded { retry_after_ms, .. }) => assert_eq!(retry_after_ms, 1000),
                other => panic!("a's fifth cannot finish in time: {other:?}"),
            }
            let b = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("b", soon()).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 5, "b waits its turn");
            drop(running);
            b.await.unwrap().unwrap();
            for q in queued {
                q.await.unwrap().unwrap();
            }
            let s = adm.stats();
            assert_eq!((s.refused_deadline, s.admitted, s.running, s.queued), (1, 6, 0, 0));
        });
    }

    /// A waiter whose turn comes too close to its deadline to finish a job
    /// (jobs of ~200 ms, 150 ms left) leaves with DEADLINE_EXCEEDED at
    /// once, before the deadline, and does not take the slot.
    #[test]
    fn a_turn_that_comes_too_late_is_shed_not_started() {
        rt().block_on(async {
            let adm = Admission::new(1, 16, 0);
            let running = adm.admit("a", None).await.unwrap();
            adm.lock().mean_job_s = Some(0.2);
            let deadline = Instant::now() + Duration::from_millis(450);
            let b = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("b", Some(deadline)).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 1, "0.2 s wait and 0.2 s run fit in 450 ms");
            tokio::time::sleep(Duration::from_millis(300)).await;
            drop(running);
            let r = b.await.unwrap();
            assert!(matches!(r, Err(ServiceError::DeadlineExceeded)), "{r:?}");
            assert!(Instant::now() < deadline, "shed at once, not at the deadline");
            let s = adm.stats();
            assert_eq!((s.shed, s.abandoned, s.running, s.queued, s.admitted), (1, 0, 0, 0, 1));
            // The slot is free for the next.
            drop(adm.admit("c", None).await.unwrap());
        });
    }

    /// With two jobs per client at most, a client's third (running or
    /// waiting) is refused at once naming the limit, another client's is
    /// not, and the count falls again as jobs end.
    #[test]
    fn one_client_may_hold_at_most_its_share() {
        rt().block_on(async {
            let adm = Admission::new(1, 16, 2);
            let running = adm.admit("a", None).await.unwrap();
            let queued = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("a", None).await.map(drop) }
            });
            tokio::task::yield_now().await;
            match adm.admit("a", None).await.map(drop) {
                Err(ServiceError::Overloaded { message, .. }) => assert!(message.contains("--max-per-client 2"), "{message}"),
                other => panic!("a's third must be refused: {other:?}"),
            }
            let b = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("b", None).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 2);
            drop(running);
            queued.await.unwrap().unwrap();
            b.await.unwrap().unwrap();
            // All of a's ended: it may send two again.
            let x = adm.admit("a", None).await.unwrap();
            let y = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("a", None).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 1);
            drop(x);
            y.await.unwrap().unwrap();
            let s = adm.stats();
            assert_eq!((s.refused_per_client, s.running, s.queued), (1, 0, 0));
            assert!(adm.lock().running_of.is_empty());
        });
    }

    /// Up to `max_running` jobs start at once without queueing.
    #[test]
    fn jobs_up_to_the_limit_start_at_once() {
        rt().block_on(async {
            let adm = Admission::new(2, 4, 0);
            let a = adm.admit("a", None).await.unwrap();
            let b = adm.admit("a", None).await.unwrap();
            assert_eq!(adm.stats().running, 2);
            let third = tokio::spawn({
                let adm = adm.clone();
                async move { adm.admit("b", None).await.map(drop) }
            });
            tokio::task::yield_now().await;
            assert_eq!(adm.stats().queued, 1);
            drop(a);
            third.await.unwrap().unwrap();
            drop(b);
            let s = adm.stats();
            assert_eq!((s.admitted, s.running, s.queued), (3, 0, 0));
        });
    }
}

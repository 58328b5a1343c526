//! A fixed set of worker threads that run one job over row bands.
//!
//! Why not rayon: injecting into a rayon pool from a foreign thread allocates
//! now and then (the injector queue grows in blocks), and the frame path must
//! not allocate after set-up. This pool allocates only in `new`; a frame costs
//! one mutex round-trip and a condvar wake per worker.
//!
//! `for_each` hands each element of a caller-owned slice (one per band, each
//! holding that band's disjoint `&mut` output rows) to exactly one thread.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;

use super::error::PolarError;

/// Type-erased job: called with band indices until they run out.
type Job = dyn Fn(usize) + Sync;

struct State {
    generation: u64,
    /// Lifetime-erased pointer to the current job; valid while `busy > 0`
    /// or the posting thread is inside `run` (it waits for `busy == 0`).
    job: Option<JobPtr>,
    busy: usize,
    shutdown: bool,
}

#[derive(Clone, Copy)]
struct JobPtr(*const Job);
// SAFETY: the pointee is `Sync`, and `run` keeps it alive until every worker
// has finished with it.
unsafe impl Send for JobPtr {}

struct Shared {
    state: Mutex<State>,
    start: Condvar,
    done: Condvar,
    next: AtomicUsize,
    count: AtomicUsize,
}

/// Persistent worker threads; `threads` counts the caller too.
pub struct BandPool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    threads: usize,
}

impl std::fmt::Debug for BandPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BandPool").field("threads", &self.threads).finish()
    }
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    // A poisoned lock only means a job panicked; the state stays consistent.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl BandPool {
    /// `threads` ≥ 1; `threads - 1` workers are spawned.
    pub fn new(threads: usize) -> Result<Self, PolarError> {
        if threads == 0 {
            return Err(PolarError::NoThreads);
        }
        let shared = Arc::new(Shared {
            state: Mutex::new(State { generation: 0, job: None, busy: 0, shutdown: false }),
            start: Condvar::new(),
            done: Condvar::new(),
            next: AtomicUsize::new(0),
            count: AtomicUsize::new(0),
        });
        let mut workers = Vec::with_capacity(threads - 1);
        for i in 1..threads {
            let sh = Arc::clone(&shared);
            let h = std::thread::Builder::new()
                .name(format!("polar-{i}"))
                .spawn(move || worker(&sh))
                .map_err(|e| PolarError::Spawn(e.to_string()))?;
            workers.push(h);
        }
        Ok(BandPool { shared, workers, threads })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Calls `f` once for every element of `items`, spread over the threads.
    pub fn for_each<T: Send>(&self, items: &mut [T], f: &(dyn Fn(&mut T) + Sync)) {
        let base = SendPtr(items.as_mut_ptr());
        let n = items.len();
        let tramp = move |i: usize| {
            if i < n {
                let b = base;
                // SAFETY: `run` hands out every index below `n` exactly once
                // (atomic counter), so the `&mut` are disjoint, and `items`
                // outlives `run`.
                f(unsafe { &mut *b.0.add(i) });
            }
        };
        self.run(n, &tramp);
    }

    /// Runs `job(i)` for i in 0..count over all threads and waits.
    fn run<'a>(&self, count: usize, job: &'a (dyn Fn(usize) + Sync + 'a)) {
        if self.workers.is_empty() || count <= 1 {
            for i in 0..count {
                job(i);
            }
            return;
        }
        let sh = &*self.shared;
        sh.next.store(0, Ordering::SeqCst);
        sh.count.store(count, Ordering::SeqCst);
        {
            let mut st = lock(&sh.state);
            // SAFETY: erases the borrow's lifetime; the guard below waits for
            // all workers before `job` goes out of scope, even on panic.
            let erased: *const Job =
                unsafe { std::mem::transmute::<&'a (dyn Fn(usize) + Sync + 'a), &'static Job>(job) };
            st.job = Some(JobPtr(erased));
            st.busy = self.workers.len();
            st.generation = st.generation.wrapping_add(1);
        }
        sh.start.notify_all();
        let _wait = WaitGuard(sh);
        drain(sh, job);
    }
}

struct SendPtr<T>(*mut T);
impl<T> Clone for SendPtr<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for SendPtr<T> {}
// SAFETY: used only to hand out disjoint elements, see `for_each`.
unsafe impl<T: Send> Send for SendPtr<T> {}
unsafe impl<T: Send> Sync for SendPtr<T> {}

/// Waits until every worker has left the current job.
struct WaitGuard<'a>(&'a Shared);
impl Drop for WaitGuard<'_> {
    fn drop(&mut self) {
        let mut st = lock(&self.0.state);
        while st.busy > 0 {
            st = self.0.done.wait(st).unwrap_or_else(|p| p.into_inner());
        }
        st.job = None;
    }
}

fn drain(sh: &Shared, job: &(dyn Fn(usize) + Sync + '_)) {
    let count = sh.count.load(Ordering::SeqCst);
    loop {
        let i = sh.next.fetch_add(1, Ordering::SeqCst);
        if i >= count {
            break;
        }
        job(i);
    }
}

fn worker(sh: &Shared) {
    let mut seen = 0u64;
    loop {
        let job = {
            let mut st = lock(&sh.state);
            while !st.shutdown && st.generation == seen {
                st = sh.start.wait(st).unwrap_or_else(|p| p.into_inner());
            }
            if st.shutdown {
                return;
            }
            seen = st.generation;
            st.job
        };
        if let Some(JobPtr(p)) = job {
            // SAFETY: the poster waits for `busy == 0` before the job dies.
            let job: &Job = unsafe { &*p };
            let _ = catch_unwind(AssertUnwindSafe(|| drain(sh, job)));
        }
        let mut st = lock(&sh.state);
        st.busy = st.busy.saturating_sub(1);
        if st.busy == 0 {
            sh.done.notify_all();
        }
    }
}

impl Drop for BandPool {
    fn drop(&mut self) {
        lock(&self.shared.state).shutdown = true;
        self.shared.start.notify_all();
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_once() {
        for threads in [1, 2, 3, 5] {
            let pool = BandPool::new(threads).unwrap();
            for round in 0..50 {
                let mut items: Vec<(usize, u32)> = (0..(round % 9)).map(|i| (i, 0)).collect();
                pool.for_each(&mut items, &|it| it.1 += 1 + it.0 as u32);
                assert!(items.iter().all(|(i, c)| *c == 1 + *i as u32));
            }
        }
        assert!(matches!(BandPool::new(0), Err(PolarError::NoThreads)));
    }
}

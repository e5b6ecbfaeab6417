//! A fixed set of worker threads for the CPU reference's row loops, made once with the engine.
//!
//! Why not rayon: a parallel loop started from outside rayon's pool pushes into its global
//! injector, which allocates a block every 63 pushes, and the frame loop must allocate nothing.
//! Here a call publishes a borrowed closure under a mutex, workers claim rows from an atomic
//! counter, and the call returns when every worker is done with it: no allocation per call.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// The job of the current call: a row closure with its lifetime erased (see `for_each_row`).
#[derive(Clone, Copy)]
struct Job {
    f: *const (dyn Fn(usize) + Sync),
    rows: usize,
}

// SAFETY: the pointee is `Sync` and outlives every use (the publishing call waits for all workers).
unsafe impl Send for Job {}

struct State {
    job: Option<Job>,
    generation: u64,
    busy: usize,
    shutdown: bool,
}

struct Shared {
    state: Mutex<State>,
    start: Condvar,
    done: Condvar,
    next_row: AtomicUsize,
}

/// Worker threads that run `f(row)` for every row of a call, the calling thread included.
pub struct RowPool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
}

impl RowPool {
    /// `threads` threads in all (the caller counts as one).
    pub fn new(threads: usize) -> RowPool {
        let shared = Arc::new(Shared {
            state: Mutex::new(State { job: None, generation: 0, busy: 0, shutdown: false }),
            start: Condvar::new(),
            done: Condvar::new(),
            next_row: AtomicUsize::new(0),
        });
        let workers = (1..threads.max(1))
            .map(|i| {
                let shared = shared.clone();
                std::thread::Builder::new().name(format!("safeuav-cpu-{i}")).spawn(move || worker(&shared)).expect("spawn CPU worker")
            })
            .collect();
        RowPool { shared, workers }
    }

    /// Threads in all, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `f(row)` once for each row in `0..rows`, spread over the threads; returns when all are done.
    pub fn for_each_row(&self, rows: usize, f: &(dyn Fn(usize) + Sync)) {
        if self.workers.is_empty() || rows < 2 {
            (0..rows).for_each(f);
            return;
        }
        // SAFETY: erases the borrow's lifetime; this call does not return before `busy` is back to 0,
        // i.e. before every worker has stopped touching `f`.
        let f: *const (dyn Fn(usize) + Sync) = unsafe { std::mem::transmute(f) };
        let job = Job { f, rows };
        self.shared.next_row.store(0, Ordering::Relaxed);
        {
            let mut s = lock(&self.shared.state);
            s.job = Some(job);
            s.generation += 1;
            s.busy = self.workers.len();
        }
        self.shared.start.notify_all();
        run_rows(&self.shared, job);
        let mut s = lock(&self.shared.state);
        while s.busy > 0 {
            s = self.shared.done.wait(s).unwrap_or_else(|p| p.into_inner());
        }
        s.job = None;
    }
}

fn lock(m: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn run_rows(shared: &Shared, job: Job) {
    // SAFETY: see `for_each_row`: the closure is alive until `busy` returns to 0.
    let f = unsafe { &*job.f };
    loop {
        let row = shared.next_row.fetch_add(1, Ordering::Relaxed);
        if row >= job.rows {
            break;
        }
        f(row);
    }
}

fn worker(shared: &Shared) {
    let mut seen = 0;
    loop {
        let job = {
            let mut s = lock(&shared.state);
            while s.generation == seen && !s.shutdown {
                s = shared.start.wait(s).unwrap_or_else(|p| p.into_inner());
            }
            if s.shutdown {
                return;
            }
            seen = s.generation;
            s.job
        };
        if let Some(job) = job {
            run_rows(shared, job);
        }
        let mut s = lock(&shared.state);
        s.busy -= 1;
        if s.busy == 0 {
            shared.done.notify_all();
        }
    }
}

impl Drop for RowPool {
    fn drop(&mut self) {
        lock(&self.shared.state).shutdown = true;
        self.shared.start.notify_all();
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

/// A mutable slice handed out by disjoint row ranges to several threads.
pub struct RowSlice<'a> {
    ptr: *mut f32,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [f32]>,
}

// SAFETY: callers of `row` guarantee that no two threads take overlapping ranges.
unsafe impl Sync for RowSlice<'_> {}

impl<'a> RowSlice<'a> {
    /// Wraps a slice for the duration of one parallel loop.
    pub fn new(data: &'a mut [f32]) -> Self {
        RowSlice { ptr: data.as_mut_ptr(), len: data.len(), _borrow: std::marker::PhantomData }
    }

    /// Elements `start..start + len`.
    ///
    /// # Safety
    /// No other live reference may overlap this range (each row is claimed once per loop).
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, start: usize, len: usize) -> &mut [f32] {
        assert!(start + len <= self.len, "row range out of bounds");
        // SAFETY: in bounds (checked); exclusivity is the caller's promise.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_runs_once_on_any_thread_count() {
        for threads in [1, 2, 4] {
            let pool = RowPool::new(threads);
            for rows in [0, 1, 7, 100] {
                let mut data = vec![0.0f32; rows * 3];
                let out = RowSlice::new(&mut data);
                pool.for_each_row(rows, &|r| {
                    // SAFETY: each row index is handed out once.
                    let row = unsafe { out.range(r * 3, 3) };
                    row.iter_mut().for_each(|v| *v += r as f32 + 1.0);
                });
                assert!(data.chunks(3).enumerate().all(|(r, c)| c.iter().all(|&v| v == r as f32 + 1.0)));
            }
        }
    }
}

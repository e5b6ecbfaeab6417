//! A fixed set of worker threads for the CPU row loops (the reference, the fast engine, the lander), made once with the engine.
//!
//! Why not rayon: a parallel loop started from outside rayon's pool pushes into its global
//! injector, which allocates a block every 63 pushes, and the frame loop must allocate nothing.
//! Here a call publishes a borrowed closure under a mutex, workers claim rows from an atomic
//! counter, and the call returns when every worker is done with it: no allocation per call.
//!
//! Panic safety: a panic in a row (on any thread) is caught where it happens; the call still waits
//! until no worker touches the closure (it borrows the caller's stack), then re-raises the panic on
//! the calling thread. Workers survive it, so neither a dangling closure nor a hang can follow.

use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// The job of the current call: a row closure with its lifetime erased (see `for_each_row`).
#[derive(Clone, Copy)]
struct Job {
    f: *const (dyn Fn(usize, usize) + Sync),
    rows: usize,
}

// SAFETY: the pointee is `Sync` and outlives every use (the publishing call waits for all workers).
unsafe impl Send for Job {}

struct State {
    job: Option<Job>,
    generation: u64,
    busy: usize,
    shutdown: bool,
    /// A worker's row panicked during the current call.
    worker_panicked: bool,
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
    /// Held for the whole of a call: calls from two threads at once take turns instead of
    /// overwriting each other's job (the pool is `Sync`). A row that calls the pool again would
    /// wait for itself: rows must not.
    calls: Mutex<()>,
}

impl RowPool {
    /// `threads` threads in all (the caller counts as one). A worker the system refuses to start
    /// is left out: the pool runs on the threads it got ([`RowPool::threads`] says how many).
    pub fn new(threads: usize) -> RowPool {
        let shared = Arc::new(Shared {
            state: Mutex::new(State { job: None, generation: 0, busy: 0, shutdown: false, worker_panicked: false }),
            start: Condvar::new(),
            done: Condvar::new(),
            next_row: AtomicUsize::new(0),
        });
        let workers = (1..threads.max(1))
            .map_while(|i| {
                let shared = shared.clone();
                std::thread::Builder::new().name(format!("safeuav-cpu-{i}")).spawn(move || worker(&shared, i)).ok()
            })
            .collect();
        RowPool { shared, workers, calls: Mutex::new(()) }
    }

    /// Threads in all, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Runs `f(row)` once for each row in `0..rows`, spread over the threads; returns when all are
    /// done. A panic in `f` is raised again here, after every worker has let go of `f`.
    pub fn for_each_row(&self, rows: usize, f: &(dyn Fn(usize) + Sync)) {
        self.for_each_row_on(rows, &|_, row| f(row));
    }

    /// As [`RowPool::for_each_row`], calling `f(thread, row)`: `thread` in `0..threads()` names the
    /// thread running the row (0 is the caller), so `f` may use scratch of that thread's own.
    pub fn for_each_row_on(&self, rows: usize, f: &(dyn Fn(usize, usize) + Sync)) {
        // Also on the caller-only path: thread index 0 is one thread at a time.
        let _turn = self.calls.lock().unwrap_or_else(|p| p.into_inner());
        if self.workers.is_empty() || rows < 2 {
            (0..rows).for_each(|row| f(0, row));
            return;
        }
        // SAFETY: erases the borrow's lifetime; this call does not return before `busy` is back to 0,
        // i.e. before every worker has stopped touching `f`.
        let f: *const (dyn Fn(usize, usize) + Sync) = unsafe { std::mem::transmute(f) };
        let job = Job { f, rows };
        self.shared.next_row.store(0, Ordering::Relaxed);
        {
            let mut s = lock(&self.shared.state);
            s.job = Some(job);
            s.generation += 1;
            s.busy = self.workers.len();
            s.worker_panicked = false;
        }
        self.shared.start.notify_all();
        let mine = catch_unwind(AssertUnwindSafe(|| run_rows(&self.shared, job, 0)));
        if mine.is_err() {
            // Stop handing out rows; the workers finish the rows they hold.
            self.shared.next_row.store(usize::MAX / 2, Ordering::Relaxed);
        }
        let worker_panicked = {
            let mut s = lock(&self.shared.state);
            while s.busy > 0 {
                s = self.shared.done.wait(s).unwrap_or_else(|p| p.into_inner());
            }
            s.job = None;
            s.worker_panicked
        };
        // Only now, with no worker touching `f`, may the caller's stack unwind.
        if let Err(payload) = mine {
            resume_unwind(payload);
        }
        if worker_panicked {
            panic!("a CPU worker thread panicked in a row loop");
        }
    }
}

fn lock(m: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn run_rows(shared: &Shared, job: Job, thread: usize) {
    // SAFETY: see `for_each_row`: the closure is alive until `busy` returns to 0.
    let f = unsafe { &*job.f };
    loop {
        let row = shared.next_row.fetch_add(1, Ordering::Relaxed);
        if row >= job.rows {
            break;
        }
        f(thread, row);
    }
}

fn worker(shared: &Shared, thread: usize) {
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
        let panicked = job.is_some_and(|job| catch_unwind(AssertUnwindSafe(|| run_rows(shared, job, thread))).is_err());
        if panicked {
            shared.next_row.store(usize::MAX / 2, Ordering::Relaxed);
        }
        let mut s = lock(&shared.state);
        s.worker_panicked |= panicked;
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
pub struct RowSlice<'a, T = f32> {
    ptr: *mut T,
    len: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: callers of `range` guarantee that no two threads take overlapping ranges; the elements
// are moved between threads only as `&mut T`, which needs `T: Send`.
unsafe impl<T: Send> Sync for RowSlice<'_, T> {}

impl<'a, T> RowSlice<'a, T> {
    /// Wraps a slice for the duration of one parallel loop.
    pub fn new(data: &'a mut [T]) -> Self {
        RowSlice { ptr: data.as_mut_ptr(), len: data.len(), _borrow: std::marker::PhantomData }
    }

    /// Elements `start..start + len`.
    ///
    /// # Safety
    /// No other live reference may overlap this range (each row is claimed once per loop).
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, start: usize, len: usize) -> &mut [T] {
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

    /// A panicking row, on the calling thread or on a worker, comes back as a panic of the call
    /// (not a hang, not a worker left on a dead closure) and the pool keeps working.
    /// Calls from two threads at once take turns: every row of each runs once, and a thread index
    /// is never in use by two threads at the same time.
    #[test]
    fn concurrent_calls_take_turns() {
        let pool = RowPool::new(3);
        let in_use: Vec<AtomicUsize> = (0..pool.threads()).map(|_| AtomicUsize::new(0)).collect();
        std::thread::scope(|s| {
            for _ in 0..2 {
                s.spawn(|| {
                    for _ in 0..50 {
                        let done: Vec<AtomicUsize> = (0..64).map(|_| AtomicUsize::new(0)).collect();
                        pool.for_each_row_on(64, &|thread, row| {
                            assert_eq!(in_use[thread].fetch_add(1, Ordering::SeqCst), 0, "thread index {thread} used twice at once");
                            done[row].fetch_add(1, Ordering::Relaxed);
                            in_use[thread].fetch_sub(1, Ordering::SeqCst);
                        });
                        assert!(done.iter().all(|d| d.load(Ordering::Relaxed) == 1));
                    }
                });
            }
        });
    }

    #[test]
    fn a_panicking_row_is_raised_in_the_caller_and_the_pool_survives() {
        let pool = RowPool::new(3);
        let caller = std::thread::current().id();
        for on_caller in [true, false] {
            let result = catch_unwind(AssertUnwindSafe(|| {
                pool.for_each_row(64, &|r| {
                    let here = std::thread::current().id() == caller;
                    if r >= 8 && here == on_caller {
                        panic!("row {r}");
                    }
                    std::thread::sleep(std::time::Duration::from_micros(200));
                })
            }));
            assert!(result.is_err(), "the panic on the {} was lost", if on_caller { "caller" } else { "worker" });
            let count = AtomicUsize::new(0);
            pool.for_each_row(100, &|_| {
                count.fetch_add(1, Ordering::Relaxed);
            });
            assert_eq!(count.load(Ordering::Relaxed), 100);
        }
    }
}

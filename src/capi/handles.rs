//! The C ABI's handle registries: which pointers `create` returned and `destroy` has not freed
//! (so a stale or foreign pointer is a status, never a dereference), and which a call is using
//! now (so a second call from another thread is refused instead of racing the first).

use crate::error::Error;
use std::collections::BTreeSet;
use std::sync::{Mutex, MutexGuard};

/// The live handles of one kind.
pub(crate) struct Handles {
    live: Mutex<BTreeSet<usize>>,
    busy: Mutex<BTreeSet<usize>>,
    /// "engine", "lander", "pipeline": what messages call it.
    what: &'static str,
}

fn lock(m: &Mutex<BTreeSet<usize>>) -> MutexGuard<'_, BTreeSet<usize>> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Handles {
    pub(crate) const fn new(what: &'static str) -> Handles {
        Handles { live: Mutex::new(BTreeSet::new()), busy: Mutex::new(BTreeSet::new()), what }
    }

    /// A handle `create` made.
    pub(crate) fn insert<T>(&self, p: *mut T) {
        lock(&self.live).insert(p as usize);
    }

    /// Forgets a handle: true when it was live (the caller then frees it, once).
    pub(crate) fn remove<T>(&self, p: *mut T) -> bool {
        !p.is_null() && lock(&self.live).remove(&(p as usize))
    }

    /// Whether `p` is a live handle.
    pub(crate) fn contains<T>(&self, p: *const T) -> bool {
        lock(&self.live).contains(&(p as usize))
    }

    /// `p` checked live: an error naming the kind when it is NULL or not live.
    pub(crate) fn check<T>(&self, p: *const T) -> Result<(), Error> {
        if p.is_null() {
            return Err(super::null(self.what));
        }
        if !self.contains(p) {
            let w = self.what;
            return Err(Error::InvalidArgument(format!("{w} is not a live {w} (never created, or already destroyed)")));
        }
        Ok(())
    }

    /// `p` for this call alone, until the claim is dropped; refused while another call holds it.
    pub(crate) fn claim<T>(&'static self, p: *const T) -> Result<Claim, Error> {
        if !lock(&self.busy).insert(p as usize) {
            let w = self.what;
            return Err(Error::InvalidArgument(format!(
                "{w} is in use by another call (a {w} must be used from one thread at a time; make one per thread)"
            )));
        }
        Ok(Claim { handles: self, p: p as usize })
    }
}

/// A handle claimed by one call.
pub(crate) struct Claim {
    handles: &'static Handles,
    p: usize,
}

impl Drop for Claim {
    fn drop(&mut self) {
        lock(&self.handles.busy).remove(&self.p);
    }
}

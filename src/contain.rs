//! Containing a dependency's panic: a decoder or reader bug on a hostile file becomes an error
//! value, silently (no "thread panicked" on stderr, which in flight software is noise at best).
//!
//! The first use chains a panic hook in front of the process's own: it stays quiet only while the
//! current thread is inside [`contained`], and hands every other panic to the previous hook
//! unchanged.

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

fn install_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
}

/// Runs `f`; a panic inside it is returned as `Err` with its message instead of unwinding further.
pub fn contained<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    install_hook();
    let was = QUIET.with(|q| q.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    result.map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".into())
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_panic_inside_is_an_error_and_outside_still_a_panic() {
        assert_eq!(super::contained(|| 7), Ok(7));
        let e = super::contained(|| -> u8 { panic!("decoder bug {}", 3) }).unwrap_err();
        assert_eq!(e, "decoder bug 3");
        assert!(std::panic::catch_unwind(|| panic!("outside")).is_err());
    }
}

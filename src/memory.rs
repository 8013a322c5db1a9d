//! Per-job memory: a counting global allocator that keeps each thread's live heap bytes and
//! their peak, so that a job in a pool reports its own peak rather than the process's.
//!
//! A job runs on one pool thread from start to end; [`JobMemory::start`] zeroes that thread's
//! counters and [`JobMemory::peak_mb`] reads the peak since. Bytes freed on another thread than
//! the one that allocated them (a record sent to the database writer, a matmul chunk stolen
//! by another pool thread) count where they are freed, so the figure is exact for the job's
//! own buffers (replay, networks, optimizer state) and approximate by such transfers.
//!
//! Underneath is mimalloc: burn allocates a fresh buffer for every tensor operation, and
//! mimalloc's thread-local free lists serve those about 10% faster than glibc's malloc for
//! TD3 updates and 20% for SAVO's many small ones (docs/performance.md).
//!
//! The library installs no allocator: a program chooses its own. `savo-sweep` installs this
//! one (`src/main.rs`):
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: savo::memory::CountingAllocator = savo::memory::CountingAllocator;
//! ```
//!
//! Under any other allocator [`JobMemory::peak_mb`] is `None` and `peak_job_mb` stays NULL.

use mimalloc::MiMalloc;
use std::alloc::{GlobalAlloc, Layout};
use std::cell::Cell;

/// mimalloc, counting per thread.
pub struct CountingAllocator;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn count(delta: isize) {
    // `try_with`: the allocator also runs while a thread's locals are being torn down.
    let _ = LIVE.try_with(|live| {
        let now = live.get() + delta;
        live.set(now);
        let _ = PEAK.try_with(|peak| {
            if now > peak.get() {
                peak.set(now);
            }
        });
    });
}

// SAFETY: every call forwards to `MiMalloc` unchanged; counting touches only const thread-locals
// without destructors, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { MiMalloc.alloc(layout) };
        if !ptr.is_null() {
            count(layout.size() as isize);
        }
        ptr
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let ptr = unsafe { MiMalloc.alloc_zeroed(layout) };
        if !ptr.is_null() {
            count(layout.size() as isize);
        }
        ptr
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { MiMalloc.dealloc(ptr, layout) };
        count(-(layout.size() as isize));
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let new = unsafe { MiMalloc.realloc(ptr, layout, new_size) };
        if !new.is_null() {
            count(new_size as isize - layout.size() as isize);
        }
        new
    }
}

// The unit tests' own program, as `src/main.rs` for the binary.
#[cfg(test)]
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Whether [`CountingAllocator`] is the program's allocator: an allocation moves this thread's
/// count only then.
pub fn counting() -> bool {
    static INSTALLED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *INSTALLED.get_or_init(|| {
        let before = LIVE.with(Cell::get);
        let probe = std::hint::black_box(Box::new([0u8; 64]));
        let after = LIVE.with(Cell::get);
        drop(probe);
        after != before
    })
}

/// The heap a job has used on its thread, measured from [`JobMemory::start`].
///
/// Scopes nest: a pool thread waiting inside one job may run another, whose counting starts
/// from zero and whose bytes are folded back into the outer job's when it ends.
pub struct JobMemory {
    outer_live: isize,
    outer_peak: isize,
    _not_send: std::marker::PhantomData<*const ()>,
}

impl JobMemory {
    /// Starts counting from zero on this thread: what was live before does not count.
    pub fn start() -> Self {
        Self {
            outer_live: LIVE.with(|l| l.replace(0)),
            outer_peak: PEAK.with(|p| p.replace(0)),
            _not_send: std::marker::PhantomData,
        }
    }

    /// Peak live heap of this thread since [`JobMemory::start`], in MiB; `None` when the
    /// program's allocator is not [`CountingAllocator`].
    pub fn peak_mb(&self) -> Option<f64> {
        counting().then(|| PEAK.with(Cell::get).max(0) as f64 / (1024.0 * 1024.0))
    }
}

impl Drop for JobMemory {
    fn drop(&mut self) {
        let (live, peak) = (LIVE.with(Cell::get), PEAK.with(Cell::get));
        LIVE.with(|l| l.set(self.outer_live + live));
        PEAK.with(|p| p.set(self.outer_peak.max(self.outer_live + peak)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_a_threads_own_allocations() {
        let memory = JobMemory::start();
        let big = vec![0u8; 8 << 20];
        std::hint::black_box(&big);
        drop(big);
        let small = vec![0u8; 1 << 20];
        std::hint::black_box(&small);
        let peak = memory.peak_mb().unwrap();
        assert!((8.0..8.5).contains(&peak), "peak {peak} MiB");
        // Another thread's allocations do not count here.
        std::thread::spawn(|| {
            std::hint::black_box(vec![0u8; 32 << 20]);
        })
        .join()
        .unwrap();
        assert_eq!(memory.peak_mb(), Some(peak));
        // A nested scope counts its own bytes, and folds them into the outer one's at its end.
        {
            let inner = JobMemory::start();
            std::hint::black_box(vec![0u8; 16 << 20]);
            assert!((16.0..16.5).contains(&inner.peak_mb().unwrap()));
        }
        let outer = memory.peak_mb().unwrap();
        assert!((17.0..17.5).contains(&outer), "{outer}");
    }
}

//! The heap by age: a global allocator over the system's that tags every block with the age it
//! was allocated in and keeps, per age, the bytes still live. A leak is memory that work leaves
//! behind, so the load test counts what the blocks allocated in one stretch of the run still
//! hold at its end. Resident memory cannot tell that apart from a pool or queue that reached a
//! new high once (Zenoh allocates its transmission batches lazily and keeps them) or from
//! allocator fragmentation, and the heap's total swings by tens of MiB with the messages in
//! flight at the moment it is read.
//!
//! Each block carries its age in a header in front of it (16 bytes, or the block's alignment if
//! larger); a block that is reallocated takes the age of its reallocation, since a buffer that
//! grows is memory added then.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicI64, AtomicUsize, Ordering::Relaxed};

/// How many ages there are: the load test's are the warm-up with the first fifth of the measured
/// run, and each fifth after it.
pub const AGES: usize = 5;

static AGE: AtomicUsize = AtomicUsize::new(0);
static LIVE: [AtomicI64; AGES] = [const { AtomicI64::new(0) }; AGES];

/// The allocator; `#[global_allocator]` it in the test binary.
pub struct HeapByAge;

/// Blocks allocated from now on are of age `age` (below [`AGES`]).
pub fn begin_age(age: usize) {
    assert!(age < AGES, "age {age} is not below {AGES}");
    AGE.store(age, Relaxed);
}

/// Bytes of the blocks allocated in `age` that are still live.
pub fn live_bytes(age: usize) -> i64 {
    LIVE[age].load(Relaxed)
}

fn header(layout: Layout) -> usize {
    layout.align().max(16)
}

fn outer(layout: Layout) -> Layout {
    // Cannot fail for a layout that the caller's own allocation could have: size + header stays
    // far below isize::MAX for any block a test makes.
    Layout::from_size_align(layout.size() + header(layout), header(layout))
        .expect("a block and its header fit a layout")
}

/// Writes `age` into the header of the block at `ptr` and counts `size` bytes to it.
///
/// # Safety
/// `ptr` is a block returned by this allocator (its header is in front of it, 8-aligned).
unsafe fn tag(ptr: *mut u8, size: usize, age: usize) {
    unsafe { (ptr.sub(8) as *mut usize).write(age) };
    LIVE[age].fetch_add(size as i64, Relaxed);
}

/// Takes the block at `ptr` of `size` bytes off the count of its age, which it returns.
///
/// # Safety
/// As [`tag`], and the block was tagged.
unsafe fn untag(ptr: *mut u8, size: usize) -> usize {
    let age = unsafe { (ptr.sub(8) as *const usize).read() };
    LIVE[age].fetch_sub(size as i64, Relaxed);
    age
}

unsafe impl GlobalAlloc for HeapByAge {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let base = unsafe { System.alloc(outer(layout)) };
        if base.is_null() {
            return base;
        }
        let ptr = unsafe { base.add(header(layout)) };
        unsafe { tag(ptr, layout.size(), AGE.load(Relaxed)) };
        ptr
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe {
            untag(ptr, layout.size());
            System.dealloc(ptr.sub(header(layout)), outer(layout));
        }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let new_layout = Layout::from_size_align(new_size, layout.align())
            .expect("realloc keeps a valid layout");
        unsafe {
            let age = untag(ptr, layout.size());
            let base = System.realloc(
                ptr.sub(header(layout)),
                outer(layout),
                outer(new_layout).size(),
            );
            if base.is_null() {
                // The old block is still there, as it was.
                tag(ptr, layout.size(), age);
                return base;
            }
            let moved = base.add(header(layout));
            tag(moved, new_size, AGE.load(Relaxed));
            moved
        }
    }
}

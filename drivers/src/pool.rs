//! Preallocated, pooled frame buffers.
//!
//! A buffer goes back to its pool only when the last holder drops it, so a
//! driver can never re-queue memory that a consumer is still reading.

use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam_queue::ArrayQueue;

/// One allocation, held as a raw pointer rather than a `Box`: drivers hand the
/// memory to a device (an Aravis stream writes into it from its own thread),
/// and a `Box` would assert unique access that the device breaks.
struct RawBuf {
    ptr: NonNull<u8>,
    cap: usize,
}

// SAFETY: RawBuf owns its allocation; access is coordinated by PooledBuf
// (shared `&[u8]` or exclusive `&mut`), like a Box<[u8]>.
unsafe impl Send for RawBuf {}
// SAFETY: as above; a shared RawBuf is only ever read.
unsafe impl Sync for RawBuf {}

impl RawBuf {
    fn new(cap: usize) -> RawBuf {
        let boxed = vec![0u8; cap].into_boxed_slice();
        let ptr = NonNull::new(Box::into_raw(boxed) as *mut u8).unwrap_or(NonNull::dangling());
        RawBuf { ptr, cap }
    }

    fn free(self) {
        let slice = std::ptr::slice_from_raw_parts_mut(self.ptr.as_ptr(), self.cap);
        // SAFETY: made by Box::into_raw in `new` with this length, freed once.
        drop(unsafe { Box::from_raw(slice) });
    }
}

struct PoolInner {
    free: ArrayQueue<RawBuf>,
    capacity_bytes: usize,
    exhausted: AtomicU64,
}

impl Drop for PoolInner {
    /// Every buffer is back by now: each PooledBuf holds the pool alive.
    fn drop(&mut self) {
        while let Some(b) = self.free.pop() {
            b.free();
        }
    }
}

/// A fixed set of equally sized byte buffers, allocated once.
#[derive(Clone)]
pub struct BufferPool {
    inner: Arc<PoolInner>,
}

/// One buffer out of a [`BufferPool`], with a valid length ≤ its capacity.
pub struct PooledBuf {
    storage: Option<RawBuf>,
    len: usize,
    pool: Arc<PoolInner>,
}

impl BufferPool {
    /// Allocates `count` buffers of `capacity_bytes` each, up front.
    pub fn new(count: usize, capacity_bytes: usize) -> Self {
        let free = ArrayQueue::new(count.max(1));
        for _ in 0..count {
            // The queue has room for exactly `count` buffers.
            if let Err(b) = free.push(RawBuf::new(capacity_bytes)) {
                b.free();
            }
        }
        BufferPool { inner: Arc::new(PoolInner { free, capacity_bytes, exhausted: AtomicU64::new(0) }) }
    }

    /// Takes a free buffer, or `None` (counted) when every buffer is in use.
    pub fn try_take(&self) -> Option<PooledBuf> {
        match self.inner.free.pop() {
            Some(storage) => Some(PooledBuf { storage: Some(storage), len: 0, pool: self.inner.clone() }),
            None => {
                self.inner.exhausted.fetch_add(1, Ordering::Relaxed);
                None
            }
        }
    }

    pub fn capacity_bytes(&self) -> usize {
        self.inner.capacity_bytes
    }

    /// Buffers currently free.
    pub fn available(&self) -> usize {
        self.inner.free.len()
    }

    /// Buffers in the pool, free or not.
    pub fn count(&self) -> usize {
        self.inner.free.capacity()
    }

    /// How often a take found the pool empty.
    pub fn exhausted_count(&self) -> u64 {
        self.inner.exhausted.load(Ordering::Relaxed)
    }
}

impl PooledBuf {
    /// The valid bytes.
    pub fn as_slice(&self) -> &[u8] {
        match &self.storage {
            // SAFETY: len ≤ cap; shared access while no `&mut` exists (borrowck).
            Some(s) => unsafe { std::slice::from_raw_parts(s.ptr.as_ptr(), self.len) },
            None => &[],
        }
    }

    /// The whole buffer, for a driver to fill; then call [`PooledBuf::set_len`].
    pub fn storage_mut(&mut self) -> &mut [u8] {
        match &mut self.storage {
            // SAFETY: exclusive access through `&mut self`.
            Some(s) => unsafe { std::slice::from_raw_parts_mut(s.ptr.as_ptr(), s.cap) },
            None => &mut [],
        }
    }

    /// The buffer's address, for a device that writes into it (DMA, an
    /// Aravis stream) while this `PooledBuf` is parked and untouched.
    pub fn as_mut_ptr(&mut self) -> *mut u8 {
        self.storage.as_ref().map_or(std::ptr::null_mut(), |s| s.ptr.as_ptr())
    }

    /// Sets the valid length, clamped to the capacity. Returns the new length.
    pub fn set_len(&mut self, len: usize) -> usize {
        self.len = len.min(self.capacity());
        self.len
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn capacity(&self) -> usize {
        self.storage.as_ref().map_or(0, |s| s.cap)
    }

    /// Copies `src` in, truncating to the capacity. Returns the bytes copied.
    pub fn fill_from(&mut self, src: &[u8]) -> usize {
        let n = src.len().min(self.capacity());
        self.storage_mut()[..n].copy_from_slice(&src[..n]);
        self.set_len(n)
    }

    /// The valid bytes, mutably (fault injection, in-place fixes).
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        let len = self.len;
        &mut self.storage_mut()[..len]
    }
}

impl Drop for PooledBuf {
    fn drop(&mut self) {
        if let Some(s) = self.storage.take() {
            // The queue was sized for every buffer, so this cannot overflow.
            if let Err(s) = self.pool.free.push(s) {
                s.free();
            }
        }
    }
}

impl std::fmt::Debug for PooledBuf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PooledBuf").field("len", &self.len).field("capacity", &self.capacity()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_return_on_last_drop() {
        let pool = BufferPool::new(2, 16);
        let a = pool.try_take().unwrap();
        let b = Arc::new(pool.try_take().unwrap());
        assert!(pool.try_take().is_none());
        assert_eq!(pool.exhausted_count(), 1);
        let b2 = b.clone();
        drop(b);
        assert_eq!(pool.available(), 0, "still held by a second consumer");
        drop(b2);
        assert_eq!(pool.available(), 1);
        drop(a);
        assert_eq!(pool.available(), 2);
    }

    #[test]
    fn fill_truncates_to_capacity() {
        let pool = BufferPool::new(1, 4);
        let mut b = pool.try_take().unwrap();
        assert_eq!(b.fill_from(&[1, 2, 3, 4, 5, 6]), 4);
        assert_eq!(b.as_slice(), &[1, 2, 3, 4]);
    }
}

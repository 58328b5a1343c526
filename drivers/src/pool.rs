//! Preallocated, pooled frame buffers.
//!
//! A buffer goes back to its pool only when the last holder drops it, so a
//! driver can never re-queue memory that a consumer is still reading.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam_queue::ArrayQueue;

struct PoolInner {
    free: ArrayQueue<Box<[u8]>>,
    capacity_bytes: usize,
    exhausted: AtomicU64,
}

/// A fixed set of equally sized byte buffers, allocated once.
#[derive(Clone)]
pub struct BufferPool {
    inner: Arc<PoolInner>,
}

/// One buffer out of a [`BufferPool`], with a valid length ≤ its capacity.
pub struct PooledBuf {
    storage: Option<Box<[u8]>>,
    len: usize,
    pool: Arc<PoolInner>,
}

impl BufferPool {
    /// Allocates `count` buffers of `capacity_bytes` each, up front.
    pub fn new(count: usize, capacity_bytes: usize) -> Self {
        let free = ArrayQueue::new(count.max(1));
        for _ in 0..count {
            // The queue has room for exactly `count` buffers.
            let _ = free.push(vec![0u8; capacity_bytes].into_boxed_slice());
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
            Some(s) => &s[..self.len],
            None => &[],
        }
    }

    /// The whole buffer, for a driver to fill; then call [`PooledBuf::set_len`].
    pub fn storage_mut(&mut self) -> &mut [u8] {
        match &mut self.storage {
            Some(s) => s,
            None => &mut [],
        }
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
        self.storage.as_ref().map_or(0, |s| s.len())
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
            let _ = self.pool.free.push(s);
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

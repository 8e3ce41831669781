//! A least-recently-used cache of decoded chunks bounded by their total byte size.

use super::chunk::RgbChunk;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

#[derive(Default)]
struct Inner {
    entries: HashMap<u32, (Arc<RgbChunk>, u64)>,
    by_age: BTreeMap<u64, u32>,
    bytes: usize,
    clock: u64,
}

/// Decoded chunks keyed by chunk index; evicts the least recently used beyond a
/// byte budget. Always keeps the most recent chunk, even if it alone exceeds it.
pub(crate) struct ChunkCache {
    budget: usize,
    inner: Mutex<Inner>,
}

impl ChunkCache {
    pub fn new(budget: usize) -> Self {
        Self {
            budget,
            inner: Mutex::new(Inner::default()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves the maps consistent (every update is
        // a few infallible steps), so a poisoned lock is safe to reuse.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn get(&self, key: u32) -> Option<Arc<RgbChunk>> {
        let mut g = self.lock();
        g.clock += 1;
        let now = g.clock;
        let (chunk, old) = {
            let e = g.entries.get_mut(&key)?;
            let old = e.1;
            e.1 = now;
            (e.0.clone(), old)
        };
        g.by_age.remove(&old);
        g.by_age.insert(now, key);
        Some(chunk)
    }

    pub fn insert(&self, key: u32, chunk: Arc<RgbChunk>) {
        let mut g = self.lock();
        g.clock += 1;
        let now = g.clock;
        let size = chunk.byte_size();
        if let Some((old_chunk, old_age)) = g.entries.insert(key, (chunk, now)) {
            g.bytes -= old_chunk.byte_size();
            g.by_age.remove(&old_age);
        }
        g.by_age.insert(now, key);
        g.bytes += size;
        while g.bytes > self.budget && g.entries.len() > 1 {
            let Some((&age, &victim)) = g.by_age.iter().next() else {
                break;
            };
            g.by_age.remove(&age);
            if let Some((c, _)) = g.entries.remove(&victim) {
                g.bytes -= c.byte_size();
            }
        }
    }

    pub fn clear(&self) {
        let mut g = self.lock();
        g.entries.clear();
        g.by_age.clear();
        g.bytes = 0;
    }

    /// Bytes held now.
    pub fn bytes(&self) -> usize {
        self.lock().bytes
    }

    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.lock().entries.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(px: usize) -> Arc<RgbChunk> {
        Arc::new(RgbChunk {
            width: px,
            height: 1,
            rgb: vec![0; 3 * px],
            valid: vec![1; px],
        })
    }

    #[test]
    fn evicts_least_recently_used_beyond_budget() {
        let c = ChunkCache::new(100);
        c.insert(1, chunk(10)); // 40 bytes
        c.insert(2, chunk(10));
        assert!(c.get(1).is_some()); // 1 is now newer than 2
        c.insert(3, chunk(10)); // 120 bytes > 100: evict 2
        assert!(c.get(2).is_none());
        assert!(c.get(1).is_some() && c.get(3).is_some());
        assert_eq!(c.bytes(), 80);
        c.insert(4, chunk(100)); // alone over budget: kept, everything else evicted
        assert_eq!(c.len(), 1);
        assert!(c.get(4).is_some());
    }
}

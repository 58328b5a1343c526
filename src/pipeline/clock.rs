//! CLOCK_MONOTONIC in nanoseconds: the one clock every stage time uses, the
//! same clock drivers stamp `host_rx_ns` with.

/// Now, CLOCK_MONOTONIC, ns.
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

//! How many malloc arenas glibc may create. candle allocates on every op, so threads that share
//! one arena serialise on its lock: a PPO update sharded over 2 threads ran at 130k
//! samples·epoch/s with one arena and 185k with one per thread (docs/scaling.md). Each arena
//! also keeps its own high-water mark, so the cap is one arena for the gRPC side plus one per
//! training thread, not glibc's default of 8 per core (docs/soak.md).

/// Lets glibc create at most `n` arenas (at least 1). Safe to call at any time: it only bounds
/// the arenas created from now on. A no-op off glibc.
pub fn cap_malloc_arenas(n: usize) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let n = n.clamp(1, i32::MAX as usize) as libc::c_int;
        // SAFETY: mallopt only tunes the allocator; M_ARENA_MAX takes any positive count.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, n);
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = n;
}

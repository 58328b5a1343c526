//! Subscriber-facing message types (filled in by the daemon issue).

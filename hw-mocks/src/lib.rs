//! Hardware stand-ins.

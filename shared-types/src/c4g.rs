//! C4G Open packets.

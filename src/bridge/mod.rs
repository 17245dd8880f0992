//! The pipe bridge: ducklane driven by an external simulator (e.g. the Duckietown gym) over
//! stdin/stdout, frame in, command out, in lockstep. See [`protocol`] for the wire format.

pub mod pipe;
pub mod protocol;

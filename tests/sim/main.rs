//! The built-in simulator: closed-loop runs through the real loop ([`closed_loop`]) and what its
//! camera shows from every start pose ([`render`]).

mod closed_loop;
mod render;

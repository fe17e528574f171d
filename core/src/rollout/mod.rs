//! The predicted trial: one step of the state distribution through the policy and the model
//! ([`propagate`]), the long-term cost over the horizon and its gradient ([`objective`]), and
//! the same chain in generic forward code for dual-number checks ([`reference`](mod@reference)).

pub mod objective;
pub mod propagate;
pub mod reference;

//! Navigation: routes, guidance and obstacle avoidance.

pub mod route;

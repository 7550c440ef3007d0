//! The learner's library: replay buffers now, the BT DQN / BT DDPG learners
//! in later issues.

pub mod replay;

//! What a run writes: JSON and Markdown reports, PNG plots, PX4 ULog and
//! the streaming flight logs (CSV, ULog, candump).

pub mod flight_logs;
pub mod plots;
pub mod report;
pub mod ulog;

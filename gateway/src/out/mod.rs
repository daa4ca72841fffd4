//! What a run writes: JSON and Markdown reports, PNG plots, PX4 ULog,
//! the streaming flight logs (CSV, ULog, candump) and a Monte Carlo
//! campaign's directory and report.

pub mod campaign_dir;
pub mod campaign_report;
pub mod flight_logs;
pub mod plots;
pub mod report;
pub mod ulog;

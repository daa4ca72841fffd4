//! Real-time scaffolding: scheduling set-up, the monotonic clock and the
//! periodic timer on absolute deadlines, latency histograms, bounded
//! record queues to other threads, and the one periodic loop that every
//! real-time process runs. Nothing here allocates after set-up.

pub mod clock;
pub mod cycle;
pub mod histogram;
pub mod record_queue;
pub mod sched;

//! A bounded, lock-free, single-producer queue from a real-time thread to
//! a non-real-time one (rtrb). Pushing never blocks: when the queue is
//! full the record is dropped and counted, so the loop keeps its period.

/// The real-time end of a record queue.
#[derive(Debug)]
pub struct RecordSink<T> {
    producer: rtrb::Producer<T>,
    dropped: u64,
}

/// A queue holding up to `capacity` records: the sink for the real-time
/// thread and the consumer for the thread that drains it.
pub fn record_queue<T>(capacity: usize) -> (RecordSink<T>, rtrb::Consumer<T>) {
    let (producer, consumer) = rtrb::RingBuffer::new(capacity);
    (
        RecordSink {
            producer,
            dropped: 0,
        },
        consumer,
    )
}

impl<T> RecordSink<T> {
    /// Hands a record over, or drops and counts it when the queue is full.
    /// Returns whether it was handed over.
    #[inline]
    pub fn push(&mut self, record: T) -> bool {
        let accepted = self.producer.push(record).is_ok();
        if !accepted {
            self.dropped += 1;
        }
        accepted
    }

    /// Records dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_and_counts() {
        let (mut sink, mut rx) = record_queue::<u32>(2);
        let accepted: Vec<bool> = (0..3).map(|i| sink.push(i)).collect();
        assert_eq!(accepted, [true, true, false]);
        assert_eq!(sink.dropped(), 1);
        assert_eq!(rx.pop().ok(), Some(0));
        assert_eq!(rx.pop().ok(), Some(1));
        assert!(rx.pop().is_err());
    }
}

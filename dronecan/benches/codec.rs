//! The DroneCAN codec alone: an ArrayCommand of four servos encoded and cut
//! into its three frames, and an AHRS solution (five frames) reassembled
//! and decoded.
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use criterion::{Criterion, criterion_group, criterion_main};
use dronecan_codec::dsdl::{actuator, ahrs};
use dronecan_codec::{
    BitWriter, BoundedVec, CanFrame, DsdlType, Reassembler, TransferHeader, for_each_frame,
};

fn bench(c: &mut Criterion) {
    let cmd = actuator::ArrayCommand {
        commands: BoundedVec::from_slice(&[1u8, 2, 3, 4].map(|id| actuator::Command {
            actuator_id: id,
            command_type: actuator::Command::COMMAND_TYPE_POSITION,
            command_value: 0.1 * f32::from(id),
        })),
    };
    let h = TransferHeader::message(8, actuator::ArrayCommand::ID, 10).expect("header");
    let mut w = BitWriter::new();
    let mut tid = 0u8;
    c.bench_function("dronecan_array_command_encode_3_frames", |b| {
        b.iter(|| {
            let mut n = 0u8;
            cmd.encode(&mut w);
            for_each_frame(&h, tid, w.bytes(), actuator::ArrayCommand::SIGNATURE, |f| {
                n = n.wrapping_add(f.data[0]);
            });
            tid = (tid + 1) & 31;
            std::hint::black_box(n)
        })
    });
    let sol = ahrs::Solution {
        orientation_xyzw: [0.01, 0.02, 0.7, 0.71],
        angular_velocity: [0.1, -0.2, 0.3],
        linear_acceleration: [0.5, -0.1, -9.8],
        ..Default::default()
    };
    let hs = TransferHeader::message(12, ahrs::Solution::ID, 40).expect("header");
    let mut frames: Vec<Vec<CanFrame>> = Vec::new();
    for t in 0..32u8 {
        let mut v = Vec::new();
        sol.encode(&mut w);
        for_each_frame(&hs, t, w.bytes(), ahrs::Solution::SIGNATURE, |f| v.push(f));
        frames.push(v);
    }
    let mut r = Reassembler::new();
    let mut k = 0usize;
    let mut time = 0.0;
    c.bench_function("dronecan_ahrs_solution_reassemble_decode_5_frames", |b| {
        b.iter(|| {
            let mut got = None;
            for f in &frames[k % 32] {
                if let Some(t) = r.push(f, true, time, |_| Some(ahrs::Solution::SIGNATURE)) {
                    got = ahrs::Solution::decode(t.payload).ok();
                }
            }
            k += 1;
            time += 0.004;
            std::hint::black_box(got)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);

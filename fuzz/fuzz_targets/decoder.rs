//! Fuzz the Protocol 1.0 decoder: arbitrary bytes in arbitrary chunks must never panic, the
//! buffer must stay bounded, and every frame it yields must be genuinely in the input and
//! re-encode to itself through the instruction and status packet types.
#![no_main]

use libfuzzer_sys::fuzz_target;
use terrastride_dxl::{Decoder, InstructionPacket, MAX_PACKET_LEN, StatusPacket};

fuzz_target!(|data: &[u8]| {
    let Some((&control, bytes)) = data.split_first() else {
        return;
    };
    // The first byte picks the LENGTH limit and the chunk size.
    let mut dec = Decoder::with_max_length(control | 0x0F);
    let chunk = usize::from(control % 17) + 1;
    for piece in bytes.chunks(chunk) {
        for frame in dec.feed(piece).flatten() {
            let mut enc = [0u8; MAX_PACKET_LEN];
            let n = frame.encode(&mut enc).expect("a decoded frame re-encodes");
            let enc = &enc[..n];
            assert!(bytes.windows(n).any(|w| w == enc));
            let mut again = [0u8; MAX_PACKET_LEN];
            if let Ok(p) = InstructionPacket::from_frame(&frame) {
                let m = p.encode(&mut again).expect("instruction re-encodes");
                assert_eq!(&again[..m], enc);
            }
            if let Ok(s) = StatusPacket::from_frame(&frame) {
                let m = s.encode(&mut again).expect("status re-encodes");
                assert_eq!(&again[..m], enc);
            }
        }
        assert!(dec.buffered() <= MAX_PACKET_LEN);
    }
    while dec.buffered() > 0 {
        dec.abandon_partial();
        for _ in dec.feed(&[]) {}
    }
});

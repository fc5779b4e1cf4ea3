//! Codec tests: the e-manual's example packets as known answers, the AX-12A register
//! map and conversions, and properties of the encoder and the resynchronising decoder.

use proptest::prelude::*;
use terrastride_dxl::ax12::{
    self, BaudRate, ComplianceSlope, Load, MovingSpeed, Position, PresentSpeed, ReturnDelay,
    Telemetry, TorqueLimit,
};
use terrastride_dxl::{
    BROADCAST_ID, Decoder, Frame, Instruction, InstructionPacket, MAX_PACKET_LEN, Params,
    StatusError, StatusPacket, SyncWrite, checksum,
};

fn decode_all(dec: &mut Decoder, bytes: &[u8]) -> Vec<Frame> {
    dec.feed(bytes).filter_map(Result::ok).collect()
}

fn one_frame(bytes: &[u8]) -> Frame {
    let frames = decode_all(&mut Decoder::new(), bytes);
    assert_eq!(frames.len(), 1, "expected one frame in {bytes:02X?}");
    frames[0]
}

// ---------------------------------------------------------------- known answers (e-manual)

#[test]
fn checksum_example_from_emanual() {
    assert_eq!(checksum(0x01, 0x05, 0x03, &[0x0C, 0x64, 0xAA]), 0xDC);
    let p = InstructionPacket::new(0x01, Instruction::write(0x0C, &[0x64, 0xAA]).unwrap());
    assert_eq!(
        p.to_vec().unwrap(),
        [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x0C, 0x64, 0xAA, 0xDC]
    );
}

#[test]
fn known_answer_ping() {
    let p = InstructionPacket::ping(1);
    let wire = [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB];
    assert_eq!(p.to_vec().unwrap(), wire);
    assert_eq!(InstructionPacket::from_frame(&one_frame(&wire)).unwrap(), p);
    let reply = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];
    let s = StatusPacket::from_frame(&one_frame(&reply)).unwrap();
    assert_eq!(s, StatusPacket::new(1, StatusError::empty()));
    assert_eq!(s.to_vec().unwrap(), reply);
}

#[test]
fn known_answer_read_present_temperature() {
    let p = InstructionPacket::read(1, 0x2B, 1);
    let wire = [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC];
    assert_eq!(p.to_vec().unwrap(), wire);
    assert_eq!(InstructionPacket::from_frame(&one_frame(&wire)).unwrap(), p);
    let reply = [0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB];
    let s = StatusPacket::from_frame(&one_frame(&reply)).unwrap();
    assert_eq!(s.u8_at(0), Some(0x20)); // 32 °C
    assert!(s.error.is_empty());
    assert_eq!(s.to_vec().unwrap(), reply);
}

#[test]
fn known_answer_broadcast_write_id() {
    let p = InstructionPacket::new(BROADCAST_ID, Instruction::write(0x03, &[0x01]).unwrap());
    let wire = [0xFF, 0xFF, 0xFE, 0x04, 0x03, 0x03, 0x01, 0xF6];
    assert_eq!(p.to_vec().unwrap(), wire);
    assert_eq!(InstructionPacket::from_frame(&one_frame(&wire)).unwrap(), p);
    assert!(!p.expects_reply(2));
}

#[test]
fn known_answer_reg_write_action_reset() {
    let reg = InstructionPacket::new(1, Instruction::reg_write(0x1E, &[0xF4, 0x01]).unwrap());
    assert_eq!(
        reg.to_vec().unwrap(),
        [0xFF, 0xFF, 0x01, 0x05, 0x04, 0x1E, 0xF4, 0x01, 0xE2]
    );
    let action = InstructionPacket::new(BROADCAST_ID, Instruction::Action);
    assert_eq!(
        action.to_vec().unwrap(),
        [0xFF, 0xFF, 0xFE, 0x02, 0x05, 0xFA]
    );
    let reset = InstructionPacket::new(0, Instruction::Reset);
    assert_eq!(
        reset.to_vec().unwrap(),
        [0xFF, 0xFF, 0x00, 0x02, 0x06, 0xF7]
    );
    let reply = [0xFF, 0xFF, 0x00, 0x02, 0x00, 0xFD];
    assert_eq!(
        StatusPacket::from_frame(&one_frame(&reply)).unwrap(),
        StatusPacket::new(0, StatusError::empty())
    );
}

#[test]
fn known_answer_sync_write() {
    // ID 0: goal 0x010, speed 0x150; ID 1: goal 0x220, speed 0x360.
    let mut sw = SyncWrite::new(0x1E, 4).unwrap();
    sw.push(0, &[0x10, 0x00, 0x50, 0x01]).unwrap();
    sw.push(1, &[0x20, 0x02, 0x60, 0x03]).unwrap();
    let p = InstructionPacket::sync_write(sw);
    let wire = [
        0xFF, 0xFF, 0xFE, 0x0E, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50, 0x01, 0x01, 0x20, 0x02,
        0x60, 0x03, 0x67,
    ];
    assert_eq!(p.to_vec().unwrap(), wire);
    let back = InstructionPacket::from_frame(&one_frame(&wire)).unwrap();
    assert_eq!(back, p);
    let Instruction::SyncWrite(body) = back.instruction else {
        panic!("not a sync write")
    };
    let entries: Vec<_> = body.entries().collect();
    assert_eq!(
        entries,
        [
            (0, &[0x10, 0x00, 0x50, 0x01][..]),
            (1, &[0x20, 0x02, 0x60, 0x03][..])
        ]
    );
}

#[test]
fn known_answer_status_error_bits() {
    // "0xFF 0xFF 0x01 0x02 0x24 0xD8": overload and overheating on ID 1.
    let s = StatusPacket::from_frame(&one_frame(&[0xFF, 0xFF, 0x01, 0x02, 0x24, 0xD8])).unwrap();
    assert_eq!(s.error, StatusError::OVERLOAD | StatusError::OVERHEATING);
    assert_eq!(s.error.to_string(), "overheating, overload");
    let bits: Vec<u8> = StatusError::NAMED.iter().map(|(f, _)| f.bits()).collect();
    assert_eq!(bits, [0x01, 0x02, 0x04, 0x08, 0x10, 0x20, 0x40]);
}

#[test]
fn instruction_decoding_rejects_malformed() {
    // PING with a parameter.
    let f = Frame {
        id: 1,
        code: 0x01,
        params: Params::from_slice(&[0]).unwrap(),
    };
    assert!(InstructionPacket::from_frame(&f).is_err());
    // Unknown instruction (BULK READ is MX-only).
    let f = Frame {
        id: 1,
        code: 0x92,
        params: Params::new(),
    };
    assert!(InstructionPacket::from_frame(&f).is_err());
    // SYNC WRITE body not a whole number of entries.
    let f = Frame {
        id: BROADCAST_ID,
        code: 0x83,
        params: Params::from_slice(&[30, 2, 1, 0x00]).unwrap(),
    };
    assert!(InstructionPacket::from_frame(&f).is_err());
    // Empty write.
    assert!(Instruction::write(30, &[]).is_err());
    assert!(Instruction::write(30, &[0; 253]).is_err());
    assert!(Instruction::write(30, &[0; 252]).is_ok());
    // A status packet cannot come from the broadcast ID.
    assert!(
        StatusPacket::new(BROADCAST_ID, StatusError::empty())
            .to_vec()
            .is_err()
    );
}

#[test]
fn encode_into_short_buffer_is_an_error() {
    let mut buf = [0u8; 5];
    assert!(InstructionPacket::ping(1).encode(&mut buf).is_err());
}

// ---------------------------------------------------------------- decoder behaviour

#[test]
fn decoder_resyncs_after_garbage() {
    let ping_reply = StatusPacket::new(7, StatusError::empty()).to_vec().unwrap();
    // A false header claiming 240 more bytes, then the real packet, then silence.
    let mut input = vec![0x00, 0x13, 0xFF, 0xFF, 0x05, 0xF0, 0x11];
    input.extend_from_slice(&ping_reply);
    let mut dec = Decoder::new();
    assert!(
        decode_all(&mut dec, &input).is_empty(),
        "waits for the false frame"
    );
    // The read times out: give up the partial frame and rescan.
    dec.abandon_partial();
    let frames = decode_all(&mut dec, &[]);
    assert_eq!(frames.len(), 1);
    assert_eq!(StatusPacket::from_frame(&frames[0]).unwrap().id, 7);
    assert_eq!(dec.buffered(), 0);

    // With a LENGTH limit the false header is rejected at once.
    let mut dec = Decoder::with_max_length(10);
    let frames = decode_all(&mut dec, &input);
    assert_eq!(frames.len(), 1);
    assert_eq!(dec.stats().bad_lengths, 1);
}

#[test]
fn decoder_rescans_inside_a_bad_checksum_frame() {
    // A corrupted packet whose parameters contain a complete valid packet.
    let inner = StatusPacket::new(9, StatusError::empty()).to_vec().unwrap();
    let mut outer = vec![0xFF, 0xFF, 0x02, (inner.len() + 2) as u8, 0x00];
    outer.extend_from_slice(&inner);
    outer.push(0x00); // wrong checksum (the right one is not 0 here)
    assert_ne!(
        checksum(0x02, outer[3], 0x00, &inner),
        0x00,
        "test premise: checksum is wrong"
    );
    let mut dec = Decoder::new();
    let events: Vec<_> = dec.feed(&outer).collect();
    assert!(matches!(
        events[0],
        Err(terrastride_dxl::DecodeError::Checksum { id: 2, .. })
    ));
    let frames: Vec<_> = events.into_iter().filter_map(Result::ok).collect();
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].id, 9);
}

#[test]
fn decoder_handles_idle_ff_runs_and_byte_at_a_time() {
    let pkt = InstructionPacket::read(4, 36, 8).to_vec().unwrap();
    let mut input = vec![0xFF; 7];
    input.extend_from_slice(&pkt);
    input.extend_from_slice(&[0xFF, 0xFF, 0xFF]);
    input.extend_from_slice(&pkt);
    let mut dec = Decoder::new();
    let mut frames = Vec::new();
    for b in &input {
        frames.extend(decode_all(&mut dec, std::slice::from_ref(b)));
    }
    assert_eq!(frames.len(), 2);
    for f in frames {
        assert_eq!(
            InstructionPacket::from_frame(&f).unwrap(),
            InstructionPacket::read(4, 36, 8)
        );
    }
}

#[test]
fn decoder_buffer_is_bounded() {
    let mut dec = Decoder::new();
    let junk: Vec<u8> = (0..10_000u32)
        .map(|i| (i * 7919 % 251) as u8 | 0x80)
        .collect();
    for chunk in junk.chunks(97) {
        let _ = dec.feed(chunk).count();
        assert!(dec.buffered() <= MAX_PACKET_LEN);
    }
    // All 0xFF forever: never a frame, never more than two bytes kept.
    let ff = [0xFF; 1000];
    assert_eq!(dec.feed(&ff).count(), 0);
    assert!(dec.buffered() <= 2);
}

// ---------------------------------------------------------------- register map, conversions

#[test]
fn register_map_matches_emanual() {
    use ax12::*;
    let expect = [
        (MODEL_NUMBER_REG, 0, 2),
        (FIRMWARE_VERSION, 2, 1),
        (ID, 3, 1),
        (BAUD_RATE, 4, 1),
        (RETURN_DELAY_TIME, 5, 1),
        (CW_ANGLE_LIMIT, 6, 2),
        (CCW_ANGLE_LIMIT, 8, 2),
        (TEMPERATURE_LIMIT, 11, 1),
        (MIN_VOLTAGE_LIMIT, 12, 1),
        (MAX_VOLTAGE_LIMIT, 13, 1),
        (MAX_TORQUE, 14, 2),
        (STATUS_RETURN_LEVEL, 16, 1),
        (ALARM_LED, 17, 1),
        (SHUTDOWN, 18, 1),
        (TORQUE_ENABLE, 24, 1),
        (LED, 25, 1),
        (CW_COMPLIANCE_MARGIN, 26, 1),
        (CCW_COMPLIANCE_MARGIN, 27, 1),
        (CW_COMPLIANCE_SLOPE, 28, 1),
        (CCW_COMPLIANCE_SLOPE, 29, 1),
        (GOAL_POSITION, 30, 2),
        (MOVING_SPEED, 32, 2),
        (TORQUE_LIMIT, 34, 2),
        (PRESENT_POSITION, 36, 2),
        (PRESENT_SPEED, 38, 2),
        (PRESENT_LOAD, 40, 2),
        (PRESENT_VOLTAGE, 42, 1),
        (PRESENT_TEMPERATURE, 43, 1),
        (REGISTERED, 44, 1),
        (MOVING, 46, 1),
        (LOCK, 47, 1),
        (PUNCH, 48, 2),
    ];
    assert_eq!(CONTROL_TABLE.len(), expect.len());
    for (reg, addr, size) in expect {
        assert_eq!((reg.address, reg.size), (addr, size), "{}", reg.name);
        assert_eq!(register_at(addr).map(|r| r.name), Some(reg.name));
        if size == 2 {
            assert_eq!(register_at(addr + 1).map(|r| r.name), Some(reg.name));
        }
    }
    // No two registers overlap, and sizes sum to the used bytes.
    for a in 0..CONTROL_TABLE_LEN as u8 {
        assert!(CONTROL_TABLE.iter().filter(|r| r.contains(a)).count() <= 1);
    }
    assert_eq!(PRESENT_POSITION.access, Access::Read);
    assert_eq!(GOAL_POSITION.access, Access::ReadWrite);
    assert_eq!(MAX_TORQUE.area, Area::Eeprom);
    assert_eq!(register_at(10), None);
    assert_eq!(register_at(45), None);
    let t = factory_table(5, 24);
    assert_eq!(u16::from_le_bytes([t[0], t[1]]), MODEL_NUMBER);
    assert_eq!((t[2], t[3], t[4], t[5], t[16]), (24, 5, 1, 250, 2));
    assert_eq!(u16::from_le_bytes([t[34], t[35]]), 1023);
}

#[test]
fn conversions_to_si() {
    // Position: 300° in 1024 steps (0–1023), centre 512 at exactly 150°.
    assert_eq!(Position::from_raw(0).unwrap().radians(), 0.0);
    let full = Position::from_raw(1023).unwrap().radians();
    assert!((full - 300f64.to_radians() * 1023.0 / 1024.0).abs() < 1e-12);
    assert!(Position::CENTER.radians_from_center().abs() < 1e-12);
    assert!((Position::CENTER.radians() - 150.0f64.to_radians()).abs() < 1e-12);
    assert_eq!(
        Position::from_radians(Position::CENTER.radians())
            .unwrap()
            .raw(),
        512
    );
    assert_eq!(
        Position::from_radians(150.1f64.to_radians()).unwrap().raw(),
        512
    );
    assert!(Position::from_radians(-0.1).is_err());
    assert!(Position::from_radians(f64::NAN).is_err());
    assert!(Position::from_raw(1024).is_err());
    assert_eq!(Position::saturating_from_radians(10.0).raw(), 1023);
    // Speed: 0.111 rpm per unit, 300 ≈ 33.3 rpm (e-manual), bit 10 = CW (negative).
    let s = PresentSpeed::from_raw(300).unwrap();
    assert!((s.rad_s() * 60.0 / std::f64::consts::TAU - 33.3).abs() < 0.01);
    assert_eq!(
        PresentSpeed::from_raw(1024 + 300).unwrap().rad_s(),
        -s.rad_s()
    );
    assert_eq!(PresentSpeed::from_raw(1024).unwrap().rad_s(), 0.0);
    assert_eq!(MovingSpeed::UNLIMITED.limit_rad_s(), None);
    assert!(
        (MovingSpeed::UNLIMITED.effective_rad_s() - 59.0 * std::f64::consts::TAU / 60.0).abs()
            < 1e-9
    );
    assert_eq!(MovingSpeed::from_rad_s(1e-6).unwrap().raw(), 1);
    assert!(MovingSpeed::from_rad_s(0.0).is_err());
    // Load: 512 CCW ≈ 50 % ≈ +0.75 N·m; 1024 + 512 the same clockwise.
    let l = Load::from_raw(512).unwrap();
    assert!((l.newton_metres() - 0.7507).abs() < 1e-3);
    assert_eq!(
        Load::from_raw(1536).unwrap().newton_metres(),
        -l.newton_metres()
    );
    assert_eq!(Load::from_raw(1023).unwrap().newton_metres(), 1.5);
    assert_eq!(Load::saturating_from_newton_metres(-9.0).raw(), 1024 + 1023);
    assert_eq!(Load::saturating_from_newton_metres(-1e-9).raw(), 0);
    assert!(Load::from_raw(2048).is_err());
    assert!((TorqueLimit::from_raw(512).unwrap().fraction() - 0.5).abs() < 1e-3);
    assert!(TorqueLimit::from_newton_metres(1.6).is_err());
    // Compliance slope steps.
    let steps: Vec<(u8, u8)> = [0u8, 3, 4, 8, 16, 32, 63, 64, 128, 254]
        .iter()
        .map(|&v| {
            (
                ComplianceSlope(v).step(),
                ComplianceSlope(v).representative(),
            )
        })
        .collect();
    assert_eq!(
        steps,
        [
            (1, 2),
            (1, 2),
            (2, 4),
            (3, 8),
            (4, 16),
            (5, 32),
            (5, 32),
            (6, 64),
            (7, 128),
            (7, 128)
        ]
    );
    // Return delay and baud.
    assert_eq!(ReturnDelay::FACTORY.micros(), 500);
    assert_eq!(ReturnDelay::from_micros(508).unwrap().raw(), 254);
    assert!(ReturnDelay::from_micros(510).is_err());
    assert_eq!(BaudRate(1).bps(), 1_000_000);
    assert_eq!(BaudRate(34).bps(), 57_142);
    assert_eq!(BaudRate::from_bps(1_000_000), Some(BaudRate(1)));
    assert_eq!(BaudRate::from_bps(57_600), Some(BaudRate(34)));
    assert_eq!(BaudRate::from_bps(115_200), Some(BaudRate(16)));
    assert!(!BaudRate(1).matches(500_000));
}

// ---------------------------------------------------------------- properties

fn arb_params(max: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), 0..=max)
}

fn arb_instruction() -> impl Strategy<Value = Instruction> {
    prop_oneof![
        Just(Instruction::Ping),
        (any::<u8>(), any::<u8>())
            .prop_map(|(address, length)| Instruction::Read { address, length }),
        (any::<u8>(), prop::collection::vec(any::<u8>(), 1..=252))
            .prop_map(|(a, d)| Instruction::write(a, &d).unwrap()),
        (any::<u8>(), prop::collection::vec(any::<u8>(), 1..=252))
            .prop_map(|(a, d)| Instruction::reg_write(a, &d).unwrap()),
        Just(Instruction::Action),
        Just(Instruction::Reset),
        (
            any::<u8>(),
            1u8..=8,
            prop::collection::vec((0u8..=253, any::<[u8; 8]>()), 1..=18)
        )
            .prop_map(|(address, l, entries)| {
                let mut sw = SyncWrite::new(address, l).unwrap();
                for (id, data) in entries {
                    if sw.push(id, &data[..usize::from(l)]).is_err() {
                        break;
                    }
                }
                Instruction::SyncWrite(sw)
            }),
    ]
}

fn arb_instruction_packet() -> impl Strategy<Value = InstructionPacket> {
    (0u8..=0xFE, arb_instruction()).prop_map(|(id, i)| InstructionPacket::new(id, i))
}

fn arb_status_packet() -> impl Strategy<Value = StatusPacket> {
    (0u8..=0xFD, any::<u8>(), arb_params(253)).prop_map(|(id, e, p)| {
        StatusPacket::with_params(id, StatusError::from_bits_retain(e), &p).unwrap()
    })
}

/// Splits `bytes` at the given cut points (taken modulo the length).
fn chunks<'a>(bytes: &'a [u8], cuts: &[usize]) -> Vec<&'a [u8]> {
    let mut at: Vec<usize> = cuts.iter().map(|c| c % (bytes.len() + 1)).collect();
    at.push(0);
    at.push(bytes.len());
    at.sort_unstable();
    at.windows(2).map(|w| &bytes[w[0]..w[1]]).collect()
}

fn decode_chunked(dec: &mut Decoder, bytes: &[u8], cuts: &[usize]) -> Vec<Frame> {
    let mut out = Vec::new();
    for c in chunks(bytes, cuts) {
        out.extend(dec.feed(c).filter_map(Result::ok));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn instruction_packets_round_trip(p in arb_instruction_packet(),
                                             cuts in prop::collection::vec(any::<usize>(), 0..6)) {
        let wire = p.to_vec().unwrap();
        prop_assert_eq!(wire.len(), p.wire_len().unwrap());
        let frames = decode_chunked(&mut Decoder::new(), &wire, &cuts);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(InstructionPacket::from_frame(&frames[0]).unwrap(), p);
    }

    #[test]
    fn status_packets_round_trip(p in arb_status_packet(),
                                        cuts in prop::collection::vec(any::<usize>(), 0..6)) {
        let wire = p.to_vec().unwrap();
        let frames = decode_chunked(&mut Decoder::new(), &wire, &cuts);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(StatusPacket::from_frame(&frames[0]).unwrap(), p);
    }

    /// Any byte stream: no panic, a bounded buffer, and every frame yielded is genuinely in the
    /// input (re-encoding it gives bytes that occur there).
    #[test]
    fn any_byte_stream_never_panics(bytes in prop::collection::vec(
                                               prop_oneof![3 => any::<u8>(), 1 => Just(0xFFu8)], 0..1500),
                                           cuts in prop::collection::vec(any::<usize>(), 0..20),
                                           max_len in 0u8..=255) {
        let mut dec = Decoder::with_max_length(max_len);
        let max_length = dec.max_length();
        for c in chunks(&bytes, &cuts) {
            for f in dec.feed(c).flatten() {
                let enc = f.to_vec().unwrap();
                prop_assert!(bytes.windows(enc.len()).any(|w| w == enc.as_slice()));
                prop_assert!(enc[3] <= max_length);
                let _ = InstructionPacket::from_frame(&f);
                let _ = StatusPacket::from_frame(&f);
            }
            prop_assert!(dec.buffered() <= MAX_PACKET_LEN);
        }
        dec.abandon_partial();
        let _ = dec.feed(&[]).count();
    }

    /// Garbage without a `FF FF` pair cannot hide a header: the packet is always found.
    #[test]
    fn valid_packet_found_after_headerless_garbage(
        garbage in prop::collection::vec(any::<u8>(), 0..300),
        p in arb_status_packet(),
        cuts in prop::collection::vec(any::<usize>(), 0..8)) {
        let mut g = garbage;
        for i in 1..g.len() {
            if g[i] == 0xFF && g[i - 1] == 0xFF { g[i] = 0xFE; }
        }
        let mut input = g;
        input.extend_from_slice(&p.to_vec().unwrap());
        let frames = decode_chunked(&mut Decoder::new(), &input, &cuts);
        prop_assert_eq!(frames.len(), 1);
        prop_assert_eq!(StatusPacket::from_frame(&frames[0]).unwrap(), p);
    }

    /// Arbitrary garbage, false headers included: after the line goes quiet (the caller's read
    /// times out and abandons partial frames) the packet is found, unless a false frame that
    /// happened to carry a valid checksum (odds 1/256 per false header) swallowed it — the
    /// decoder never loses a packet silently.
    #[test]
    fn valid_packet_found_again_after_garbage(
        garbage in prop::collection::vec(prop_oneof![2 => any::<u8>(), 1 => Just(0xFFu8)], 0..300),
        p in arb_status_packet(),
        cuts in prop::collection::vec(any::<usize>(), 0..8)) {
        let mut input = garbage;
        input.extend_from_slice(&p.to_vec().unwrap());
        let mut dec = Decoder::new();
        let mut frames = decode_chunked(&mut dec, &input, &cuts);
        while dec.buffered() > 0 {
            dec.abandon_partial();
            frames.extend(dec.feed(&[]).filter_map(Result::ok));
        }
        let target = p.to_frame();
        prop_assert!(frames.contains(&target) || frames.iter().any(|f| *f != target),
                     "packet lost without a false frame: {:?}", frames);
        if frames.iter().all(|f| *f == target) {
            prop_assert_eq!(frames.len(), 1);
        }
    }

    #[test]
    fn telemetry_bytes_round_trip(pos in 0u16..=1023, speed in 0u16..=2047, load in 0u16..=2047,
                                         v in any::<u8>(), t in any::<u8>()) {
        let tel = Telemetry {
            position: Position::from_raw(pos).unwrap(),
            speed: PresentSpeed::from_raw(speed).unwrap(),
            load: Load::from_raw(load).unwrap(),
            voltage: ax12::Voltage(v),
            temperature: ax12::Temperature(t),
        };
        prop_assert_eq!(Telemetry::from_bytes(&tel.to_bytes()).unwrap(), tel);
    }

    #[test]
    fn si_conversions_round_trip(raw in 0u16..=1023, signed in 0u16..=2047) {
        let p = Position::from_raw(raw).unwrap();
        prop_assert_eq!(Position::from_radians(p.radians()).unwrap(), p);
        prop_assert_eq!(Position::from_radians_from_center(p.radians_from_center()).unwrap(), p);
        let l = Load::from_raw(signed).unwrap();
        let back = Load::saturating_from_newton_metres(l.newton_metres());
        prop_assert_eq!(back.newton_metres(), l.newton_metres()); // 1024 and 0 are both zero
        let s = PresentSpeed::from_raw(signed).unwrap();
        prop_assert_eq!(PresentSpeed::saturating_from_rad_s(s.rad_s()).rad_s(), s.rad_s());
        let tl = TorqueLimit::from_raw(raw).unwrap();
        prop_assert_eq!(TorqueLimit::from_newton_metres(tl.newton_metres()).unwrap(), tl);
    }
}

//! Decoding arbitrary bytes, IDs and log lines never panics.

use embedded_can::Frame;
use proptest::prelude::*;
use tldv::bus::candump::{parse_line, IfaceName, LogRecord};
use tldv::bus::Timestamp;
use tldv::codec::{make_id, CanFrame, Database};
use tldv::signals::{HeadDopplerDecoder, DEFAULT_DBC};
use tldv::tools::dump::{json_value, text_line, Dumper};

fn frame_strategy() -> impl Strategy<Value = CanFrame> {
    // Bias IDs toward the DBC's 0x300..0x306 so most frames hit real messages.
    let id = prop_oneof![
        (0x300u32..0x307).prop_map(|i| (i, false)),
        (0u32..0x800).prop_map(|i| (i, false)),
        (0u32..0x2000_0000).prop_map(|i| (i, true)),
    ];
    let len = prop_oneof![0usize..=8, Just(12usize), Just(64usize)];
    (id, len, proptest::collection::vec(any::<u8>(), 64)).prop_map(|((id, ext), len, bytes)| {
        let id = make_id(id, ext).unwrap_or_else(|| make_id(0, false).unwrap());
        CanFrame::new_data(id, &bytes[..len]).unwrap()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn dumper_and_head_decoder_never_panic(frames in proptest::collection::vec(frame_strategy(), 1..20)) {
        let db = Database::from_dbc_str(DEFAULT_DBC).unwrap();
        let mut head = HeadDopplerDecoder::new(&db).unwrap();
        let mut d = Dumper::new(db);
        for (i, frame) in frames.iter().enumerate() {
            let rec = LogRecord {
                t: Timestamp { secs: 1_700_000_000, micros: i as u32 * 997 },
                iface: IfaceName::new("vcan0").unwrap(),
                frame: *frame,
            };
            let r = d.process(&rec);
            let line = text_line(&r);
            prop_assert!(line.starts_with("(1700000000."));
            let _ = json_value(&r).to_string();
            let _ = head.decode(frame);
        }
    }

    #[test]
    fn candump_parser_never_panics(s in "\\PC{0,80}") {
        let _ = parse_line(&s, 1);
    }

    #[test]
    fn candump_parser_never_panics_on_near_misses(
        ts in "\\([0-9]{0,12}\\.[0-9]{0,10}\\)", iface in "[a-z0-9]{0,20}",
        id in "[0-9A-Fa-f]{0,9}", sep in "#{0,3}", data in "[0-9A-FRr.]{0,140}"
    ) {
        let line = format!("{ts} {iface} {id}{sep}{data}");
        if let Ok(r) = parse_line(&line, 1) {
            // Whatever parses must format back to something that parses to the same record.
            let again = tldv::bus::candump::format_line(r.t, r.iface.as_str(), &r.frame);
            prop_assert_eq!(parse_line(&again, 1).unwrap(), r);
        }
    }

    #[test]
    fn arbitrary_dbc_text_never_panics(s in "(BO_ [0-9]{1,4} [A-Z]{1,3}: [0-9]{1,2} X\n( SG_ [a-z]{1,3}( M| m[0-9])? : [0-9]{1,3}\\|[0-9]{1,2}@[01][+-] \\([0-9.-]{1,4},[0-9.-]{1,3}\\) \\[[0-9.-]{1,4}\\|[0-9.-]{1,4}\\] \"\" X\n){0,4}){1,3}") {
        let text = format!("VERSION \"\"\nNS_ :\nBS_:\nBU_: X\n{s}");
        if let Ok(db) = Database::from_dbc_str(&text) {
            for m in db.messages() {
                let mut f = m.new_frame();
                for sig in &m.signals {
                    let _ = sig.encode(f.data_mut(), 1e300);
                    let _ = sig.encode(f.data_mut(), -1e300);
                    let _ = sig.decode(f.data());
                }
            }
        }
    }
}

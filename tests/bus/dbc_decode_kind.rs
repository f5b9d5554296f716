//! Send vs decode databases, and what `tldv dump` prints for DBCs a vehicle ships: every
//! gateway rule that makes a send DBC fail leaves a decode DBC loadable; the placeholder
//! message is skipped; long names; precision from the scale; choices by name; a multiplexer
//! value named only in its value table; several `--dbc`.

use crate::common::{assert_ok, json_lines};
use embedded_can::Frame;
use std::path::PathBuf;
use std::process::Command;
use tldv::bus::candump::parse_line;
use tldv::codec::{Database, DbcKind, ValueKind};
use tldv::tools::dump::{json_value_opts, text_line, Dumper};

fn dbc(messages: &str, tail: &str) -> String {
    format!("VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A B\n\n{messages}\n\n{tail}\n")
}

fn both(text: &str) -> (Result<Database, String>, Database) {
    let send = Database::from_dbc_str_kind(text, DbcKind::Send).map_err(|e| e.to_string());
    let decode = Database::from_dbc_str_kind(text, DbcKind::Decode)
        .unwrap_or_else(|e| panic!("decode database refused: {e}"));
    (send, decode)
}

/// The decode database of `text`, whose send database must be refused with a message
/// containing `refusal`.
fn decode_only(text: &str, refusal: &str) -> Database {
    let (send, decode) = both(text);
    match send {
        Ok(_) => panic!("a send database accepted what it must refuse ({refusal})"),
        Err(e) => assert!(e.contains(refusal), "{e}"),
    }
    decode
}

#[test]
fn not_available_inside_the_range_fails_only_a_send_dbc() {
    let text = dbc(
        "BO_ 1 M: 1 A\n SG_ P : 0|2@1+ (1,0) [0|3] \"\" B",
        "VAL_ 1 P 0 \"released\" 1 \"not_available\" 2 \"pressed\" 3 \"error\" ;",
    );
    let decode = decode_only(&text, "lies inside the valid range");
    let s = &decode.messages()[0].signals[0];
    // Decoding narrows nothing: the full DBC range stays.
    assert_eq!((s.phys_lo, s.phys_hi), (0.0, 3.0));
    assert_eq!(s.choice(1), Some("not_available"));
}

#[test]
fn range_outside_the_raw_field_fails_only_a_send_dbc() {
    let text = dbc(
        "BO_ 1 M: 2 A\n SG_ S : 0|16@1+ (1,0) [2147483648|4294967295] \"\" B",
        "",
    );
    let decode = decode_only(&text, "leaves nothing the raw field");
    let s = &decode.messages()[0].signals[0];
    assert_eq!((s.phys_lo, s.phys_hi), (0.0, 65535.0));
    // Encoding saturates inside the raw field, never panics.
    assert_eq!(s.raw_from_phys(1e12), Some(65535));
}

#[test]
fn bad_e2e_layout_overlap_and_duplicate_ids_fail_only_a_send_dbc() {
    let e2e = dbc(
        "BO_ 1 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" B",
        "BA_DEF_ BO_ \"TLDV_E2EDataID\" INT -1 65535;\nBA_ \"TLDV_E2EDataID\" BO_ 1 5;",
    );
    let decode = decode_only(&e2e, "no signal named *_CRC");
    assert!(decode.messages()[0].e2e.is_none());

    let overlap = dbc(
        "BO_ 1 M: 2 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" B\n SG_ Y : 4|8@1+ (1,0) [0|0] \"\" B",
        "",
    );
    let decode = decode_only(&overlap, "overlaps signal X");
    assert_eq!(decode.messages()[0].signals.len(), 2);

    let dup = dbc(
        "BO_ 1 First: 1 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" B\n\nBO_ 1 Second: 1 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" B",
        "",
    );
    let decode = decode_only(&dup, "duplicate CAN ID");
    // As in cantools, the later message owns the ID.
    let id = decode.messages()[0].id;
    assert_eq!(decode.message(id).unwrap().name, "Second");
}

#[test]
fn placeholder_message_is_skipped_and_long_names_are_used() {
    let text = dbc(
        "BO_ 5 Short: 2 A\n SG_ S : 0|16@1+ (1,0) [0|0] \"\" B\n\n\
         BO_ 3221225472 VECTOR__INDEPENDENT_SIG_MSG: 0 Vector__XXX\n SG_ Orphan : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX",
        "BA_DEF_ SG_ \"SystemSignalLongSymbol\" STRING ;\nBA_DEF_ BO_ \"SystemMessageLongSymbol\" STRING ;\n\
         BA_ \"SystemSignalLongSymbol\" SG_ 5 S \"A_Signal_Name_Longer_Than_32_Characters\";\n\
         BA_ \"SystemMessageLongSymbol\" BO_ 5 \"A_Message_Name_Longer_Than_32_Characters\";",
    );
    let (send, decode) = both(&text);
    for db in [send.unwrap(), decode] {
        assert_eq!(db.messages().len(), 1);
        let m = &db.messages()[0];
        assert_eq!(m.name, "A_Message_Name_Longer_Than_32_Characters");
        assert_eq!(m.signals[0].name, "A_Signal_Name_Longer_Than_32_Characters");
    }
}

#[test]
fn float_of_the_wrong_width_is_a_clear_error() {
    let text = dbc(
        "BO_ 1 M: 2 A\n SG_ F : 0|16@1- (1,0) [0|0] \"\" B",
        "SIG_VALTYPE_ 1 F : 1;",
    );
    let e = Database::from_dbc_str_kind(&text, DbcKind::Decode).unwrap_err();
    assert!(
        e.to_string()
            .contains("IEEE float (SIG_VALTYPE_) of 16 bits"),
        "{e}"
    );
}

#[test]
fn float_and_double_round_trip() {
    let text = dbc(
        "BO_ 1 M: 8 A\n SG_ F : 0|32@1- (1,0) [0|0] \"\" B\n SG_ G : 39|32@0- (2,1) [0|0] \"\" B\n\nBO_ 2 D: 8 A\n SG_ D : 0|64@1- (1,0) [0|0] \"\" B",
        "SIG_VALTYPE_ 1 F : 1;\nSIG_VALTYPE_ 1 G : 1;\nSIG_VALTYPE_ 2 D : 2;",
    );
    let db = Database::from_dbc_str_kind(&text, DbcKind::Decode).unwrap();
    let m = db.message_by_name("M").unwrap();
    assert_eq!(m.signals[0].value_kind, ValueKind::Float32);
    let f = m.encode_named(&[("F", -1.5), ("G", 7.0)]).unwrap();
    // -1.5f32 = 0xBFC00000, little endian in bytes 0..4. G is stored as (7 - 1) / 2 = 3.0f32
    // and must read back as exactly 7 (3 × 2 + 1; every step exact in binary).
    assert_eq!(&f.data()[..4], &[0x00, 0x00, 0xC0, 0xBF]);
    let s = &m.signals[1];
    assert_eq!(s.phys_from_raw(s.decode_raw(f.data())), 7.0);
    let d = db.message_by_name("D").unwrap();
    let f = d.encode_named(&[("D", std::f64::consts::PI)]).unwrap();
    assert_eq!(f.data(), &std::f64::consts::PI.to_le_bytes());
}

fn dump_one(db: Database, line: &str) -> (String, serde_json::Value) {
    let mut d = Dumper::new(db);
    let r = parse_line(line, 1).unwrap();
    let p = d.process(&r);
    (text_line(&p), json_value_opts(&p, true))
}

#[test]
fn tiny_scale_prints_the_digits_its_step_has() {
    let text = dbc(
        "BO_ 1 M: 4 A\n SG_ C : 0|16@1- (9.53e-07,0) [0|0] \"1/m\" B\n SG_ K : 16|16@1+ (9.5367431640625e-07,0) [0|0] \"\" B",
        "",
    );
    let db = Database::from_dbc_str_kind(&text, DbcKind::Decode).unwrap();
    // C raw 24520 = 0x5FC8; K raw 1 = the step 2^-20.
    let (t, j) = dump_one(db, "(1700000000.000000) vcan0 001#C85F0100");
    assert!(t.contains(" C=0.023367560 1/m "), "{t}");
    assert!(t.contains(" K=0.00000095367431640625"), "{t}");
    // JSON: the same value as a number, 24520 × 9.53e-07 to f64 rounding (1e-15 relative).
    let c = j["signals"]["C"].as_f64().unwrap();
    assert!((c - 0.02336756).abs() < 1e-15, "{c}");
}

#[test]
fn multiplexer_value_named_only_in_the_value_table_decodes_the_multiplexer() {
    let text = dbc(
        "BO_ 1 M: 2 A\n SG_ Mode M : 0|8@1+ (1,0) [0|0] \"\" B\n SG_ V m0 : 8|8@1+ (1,0) [0|0] \"\" B",
        "VAL_ 1 Mode 0 \"run\" 2 \"idle\" ;",
    );
    let db = Database::from_dbc_str_kind(&text, DbcKind::Decode).unwrap();
    let (t, j) = dump_one(db.clone(), "(1700000000.000000) vcan0 001#0205");
    assert_eq!(t, "(1700000000.000000) vcan0 001#0205 M Mode=2 (idle)");
    assert_eq!(j["signals"], serde_json::json!({"Mode": "idle"}));
    assert!(j["error"].is_null());
    // A value neither named nor selecting a signal is still an error.
    let (t, _) = dump_one(db, "(1700000000.000000) vcan0 001#0305");
    assert!(
        t.contains("[error: M: multiplexer value 3 is not defined in the DBC]"),
        "{t}"
    );
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn several_dbc_flags_decode_each_ecus_frames() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("mixed.log");
    std::fs::write(
        &log,
        "(1700000000.000000) can0 100#8C0A0B0C00000000\n\
         (1700000000.001000) can0 300#8510D20400000000\n\
         (1700000000.001500) can0 301#5D70A1FF9600DC05\n\
         (1700000000.002000) can0 0CF004FE#0000006E3E000000\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_tldv"))
        .args(["dump", "--json", "--choice-names"])
        .arg("--dbc")
        .arg(root().join("tests/golden/dbc/candb_vendor_cp1252.dbc"))
        .arg("--dbc")
        .arg(root().join("dbc/tldv.dbc"))
        .arg("--dbc")
        .arg(root().join("tests/golden/dbc/j1939_fd_utf8_bom.dbc"))
        .arg("--log")
        .arg(&log)
        .output()
        .unwrap();
    assert_ok(&out, "tldv dump --json (three DBCs)");
    let rows = json_lines(&out);
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    // 0x300 is in the vendor DBC and in tldv's: the first --dbc given owns it.
    assert_eq!(names, ["EngineData", "ModeMux", "TLDV_Angles", "EEC1"]);
    // EngineSpeed raw 0x0A8C = 2700 × 0.125 rpm; EEC1 raw 0x3E6E = 15982 × 0.125 rpm.
    assert_eq!(rows[0]["signals"]["EngineSpeed"], 337.5);
    assert_eq!(rows[2]["signals"]["PitchAngle"], 1.5);
    assert_eq!(rows[3]["signals"]["EngineSpeed"], 1997.75);
    assert_eq!(
        rows[3]["signals"]["EngineStarterMode"],
        "start not requested"
    );
}

#[test]
fn cp1252_units_and_comments_read_as_text() {
    let db = Database::load_file(
        &root().join("tests/golden/dbc/candb_vendor_cp1252.dbc"),
        DbcKind::Decode,
    )
    .unwrap();
    let m = db.message_by_name("EngineData").unwrap();
    let s = &m.signals[m.signal_index("CoolantTemp").unwrap()];
    assert_eq!(s.unit, "°C");
    assert_eq!(
        s.comment.as_deref(),
        Some("Kühlmitteltemperatur in °C\r\nzweite Zeile")
    );
    assert_eq!(m.cycle_time_ms, Some(10));
    assert!(db.message_by_name("VECTOR__INDEPENDENT_SIG_MSG").is_none());
}

#[test]
fn escaped_quotes_in_strings_read_as_quotes() {
    let text = dbc(
        "BO_ 1 M: 1 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\\\"u\\\"\" B",
        "CM_ SG_ 1 S \"say \\\"hi\\\"\";\nVAL_ 1 S 1 \"switch to \\\"Stop\\\"\" ;",
    );
    let db = Database::from_dbc_str_kind(&text, DbcKind::Decode).unwrap();
    let s = &db.messages()[0].signals[0];
    assert_eq!(s.choice(1), Some("switch to \"Stop\""));
    assert_eq!(s.comment.as_deref(), Some("say \"hi\""));
    assert_eq!(s.unit, "\"u\"");
}

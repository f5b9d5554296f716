//! The start-up requirement check refuses a DBC that lacks what the gateway needs, and says
//! which message and signal, and what is needed versus what is there.

use tldv::codec::{Database, DbcError};
use tldv::signals::{GatewayEncoder, HeadDopplerDecoder, DEFAULT_DBC};

fn with_edit(from: &str, to: &str) -> String {
    assert!(
        DEFAULT_DBC.contains(from),
        "test edit target not in the DBC: {from}"
    );
    DEFAULT_DBC.replace(from, to)
}

fn encoder_error(text: &str) -> String {
    let db = Database::from_dbc_str(text).expect("edited DBC should still parse");
    match GatewayEncoder::new(db) {
        Ok(_) => panic!("encoder accepted a DBC that does not meet the requirements"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn default_dbc_meets_requirements() {
    assert!(GatewayEncoder::from_default_dbc().is_ok());
    assert!(HeadDopplerDecoder::new(&Database::from_dbc_str(DEFAULT_DBC).unwrap()).is_ok());
}

#[test]
fn missing_signal_is_named() {
    let e = encoder_error(&with_edit(
        " SG_ Vz : 48|16@1- (0.001,0) [-32.768|32.767] \"m/s\" VEHICLE\n",
        "",
    ));
    assert!(e.contains("message TLDV_Velocity has no signal Vz"), "{e}");
}

#[test]
fn too_small_range_says_need_and_have() {
    // 8-bit vx at 0.01 m/s reaches only ±1.28 m/s.
    let e = encoder_error(&with_edit(
        "SG_ Vx : 16|16@1- (0.01,0) [-327.68|327.67]",
        "SG_ Vx : 16|8@1- (0.01,0) [-327.68|327.67]",
    ));
    assert!(
        e.contains("TLDV_Velocity.Vx: range [-100, 100] needed, DBC encodes only [-1.28, 1.27]"),
        "{e}"
    );
}

#[test]
fn coarse_resolution_and_missing_message_are_all_listed() {
    let text = with_edit(
        "SG_ SlipAngle : 16|16@1- (0.01,0)",
        "SG_ SlipAngle : 16|16@1- (0.1,0)",
    )
    .replace("BO_ 772 TLDV_Distance:", "BO_ 772 TLDV_Odometer:");
    let e = encoder_error(&text);
    assert!(
        e.contains("TLDV_Angles.SlipAngle: resolution 0.01 or finer needed, DBC has 0.1"),
        "{e}"
    );
    assert!(e.contains("message TLDV_Distance is missing"), "{e}");
}

#[test]
fn e2e_attribute_required_on_protected_messages() {
    let e = encoder_error(&with_edit("BA_ \"TLDV_E2EDataID\" BO_ 768 768;\n", ""));
    assert!(e.contains("TLDV_Velocity") && e.contains("E2E"), "{e}");
}

#[test]
fn broken_layouts_are_refused_at_load() {
    // A signal past the end of the frame.
    let text = with_edit("SG_ Vz : 48|16@1-", "SG_ Vz : 56|16@1-");
    let e = Database::from_dbc_str(&text).unwrap_err().to_string();
    assert!(
        e.contains("TLDV_Velocity") && e.contains("Vz") && e.contains("do not fit"),
        "{e}"
    );
    // Overlapping signals.
    let text = with_edit("SG_ Vy : 32|16@1-", "SG_ Vy : 24|16@1-");
    let e = Database::from_dbc_str(&text).unwrap_err().to_string();
    assert!(e.contains("Vy") && e.contains("overlaps signal Vx"), "{e}");
    // Two signals of one name in one message: JSON kept one value and CSV wrote two columns
    // `T.S,T.S`; now refused at load, naming both, whether for sending or decoding.
    let text = with_edit("SG_ Vy : 32|16@1-", "SG_ Vx : 32|16@1-");
    for kind in [tldv::codec::DbcKind::Send, tldv::codec::DbcKind::Decode] {
        let e = Database::from_dbc_str_kind(&text, kind)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("TLDV_Velocity")
                && e.contains("Vx")
                && e.contains("two signals of this name"),
            "{kind:?}: {e}"
        );
    }
    // Not a DBC at all.
    assert!(matches!(
        Database::from_dbc_str("BO_ nonsense"),
        Err(DbcError::Parse(_))
    ));
}

#[test]
fn head_decoder_requirements() {
    let text = with_edit(
        "SG_ Head2_Freq m1 : 8|32@1- (1,0) [-2147483648|2147483647]",
        "SG_ Head2_Freq m1 : 8|32@1- (10,0) [-2147483648|2147483647]",
    );
    let e = HeadDopplerDecoder::new(&Database::from_dbc_str(&text).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("TLDV_HeadDoppler.Head2_Freq: resolution 1 or finer needed, DBC has 10"),
        "{e}"
    );
}

#[test]
fn signal_on_the_wrong_page_is_refused() {
    let e = encoder_error(&with_edit(
        "SG_ Beam3Snr m0 : 40|8@1+",
        "SG_ Beam3Snr m9 : 40|8@1+",
    ));
    assert!(
        e.contains("TLDV_Quality") && e.contains("Beam3Snr") && e.contains("page 0"),
        "{e}"
    );
}

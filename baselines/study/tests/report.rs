//! The protocol's report folder (report.md, manifest, traces and plots).

use std::sync::OnceLock;

use ridegym_control::protocol::{
    ProtocolConfig, ProtocolResult, explain_differences, run_protocol,
};
use ridegym_study::report::{ReportSection, append_section, missing_files, write_report};

/// The protocol with traces (about 3 s).
fn protocol() -> &'static ProtocolResult {
    static R: OnceLock<ProtocolResult> = OnceLock::new();
    R.get_or_init(|| {
        run_protocol(&ProtocolConfig {
            keep_traces: true,
            ..ProtocolConfig::default()
        })
        .expect("protocol runs")
    })
}

/// The report folder holds every file its manifest and report.md list, and a section added
/// later (as the optimiser will) is listed too; a section naming a missing file is refused.
#[test]
fn report_folder_has_every_file_it_lists() {
    let dir = std::env::temp_dir().join(format!("ridegym-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let md = write_report(&dir, protocol(), &explain_differences(protocol())).unwrap();
    assert!(missing_files(&dir).unwrap().is_empty());
    std::fs::write(dir.join("extra.csv"), "a,b\n1,2\n").unwrap();
    append_section(
        &dir,
        ReportSection {
            title: "Tables 3-5".into(),
            markdown: "optimiser".into(),
            files: vec!["extra.csv".into()],
        },
    )
    .unwrap();
    assert!(missing_files(&dir).unwrap().is_empty());
    let text = std::fs::read_to_string(&md).unwrap();
    // Every Markdown link target exists.
    for part in text.split("](").skip(1) {
        let target = &part[..part.find(')').unwrap()];
        assert!(dir.join(target).is_file(), "{target}");
    }
    for f in [
        "traces_25kmh_A.csv",
        "traces_45kmh_D.csv",
        "traces_25kmh.png",
        "peaks_45kmh.png",
        "extra.csv",
    ] {
        assert!(text.contains(f), "{f}");
    }
    assert!(text.contains("## Tables 3-5"));
    assert!(
        append_section(
            &dir,
            ReportSection {
                title: "bad".into(),
                markdown: String::new(),
                files: vec!["nope.png".into()],
            },
        )
        .is_err()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

//! The Python client's metric names are generated from the wire types: the checked-in
//! `clients/python/src/seasim/_metrics.py` is what [`generated`] writes. After a change to the
//! metrics, `SEASIM_BLESS=1 cargo test -p seasim-api --test python_names` writes it again.

use seasim_api::{METRIC_KEYS, MOTOR_METRIC_KEYS};
use std::fmt::Write as _;

/// The module's text.
fn generated() -> String {
    let mut out = String::from(
        "\"\"\"The metric names of a run, generated from the server's wire types (`seasim_api::METRIC_KEYS`).\n\
         \n\
         Do not edit: `SEASIM_BLESS=1 cargo test -p seasim-api --test python_names` writes this file.\n\
         \"\"\"\n\
         \n\
         #: The metrics of a run, in the server's column order (a sweep's table can be sorted by any).\n\
         METRIC_KEYS: tuple[str, ...] = (\n",
    );
    for k in METRIC_KEYS {
        let _ = writeln!(out, "    \"{k}\",");
    }
    out.push_str(
        ")\n\n#: The metrics only a run on the electromechanical plant has (its voltage and current).\n\
         MOTOR_METRIC_KEYS: frozenset[str] = frozenset(\n    {",
    );
    let motor: Vec<String> = MOTOR_METRIC_KEYS
        .iter()
        .map(|k| format!("\"{k}\""))
        .collect();
    out.push_str(&motor.join(", "));
    out.push_str("}\n)\n");
    out
}

#[test]
fn the_python_clients_metric_names_are_generated_from_the_wire_types() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../clients/python/src/seasim/_metrics.py");
    let text = generated();
    if std::env::var("SEASIM_BLESS").is_ok_and(|v| v == "1") {
        std::fs::write(&path, &text).expect("write the Python module");
    }
    let checked_in = std::fs::read_to_string(&path).expect("read the Python module");
    assert_eq!(
        checked_in,
        text,
        "{} is not what the wire types generate; write it again with SEASIM_BLESS=1",
        path.display()
    );
}

//! Templates are checked at load: a slot a task does not fill, a missing slot
//! or answer form, a broken file: each is an error naming the file and place.

use std::path::Path;

use saqa::tasks::{TaskId, Template, Templates};

fn bundled_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/templates"))
}

/// A copy of the bundled templates with one file edited.
fn edited(
    task: &str,
    edit: impl FnOnce(&mut serde_json::Value),
) -> (tempfile::TempDir, Result<Templates, String>) {
    let tmp = tempfile::tempdir().unwrap();
    for id in TaskId::ALL {
        let name = format!("{}.json", id.code());
        std::fs::copy(bundled_dir().join(&name), tmp.path().join(&name)).unwrap();
    }
    let path = tmp.path().join(format!("{task}.json"));
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let r = Templates::load_dir(tmp.path()).map_err(|e| e.to_string());
    (tmp, r)
}

#[test]
fn bundled_templates_load_and_the_paper_phrasing_is_first() {
    let t = Templates::bundled().unwrap();
    let from_dir = Templates::load_dir(bundled_dir()).unwrap();
    for id in TaskId::ALL {
        assert!(t.of(id).questions.len() >= 3, "{id} has paraphrases");
        assert_eq!(t.of(id).questions, from_dir.of(id).questions);
    }
    let paper = [
        (
            TaskId::Sp01,
            "For a potential future position at ({x}, {y}), is it in a drivable area?",
        ),
        (
            TaskId::Sp02,
            "Identify the object in <{camera}, {x1}, {y1}, {x2}, {y2}> and describe its 3D information.",
        ),
        (
            TaskId::Sp03,
            "Identify the object cued by the arrow and describe its 3D information.",
        ),
        (
            TaskId::Sp04,
            "Identify the object in the masked region and describe its 3D information.",
        ),
        (
            TaskId::Sr01,
            "What objects are on the lane defined by points {p1}, {p2}, {p3}?",
        ),
        (
            TaskId::Sr02,
            "What is the nearest object in the {direction} direction?",
        ),
        (
            TaskId::Sr03,
            "Please determine the metric distance (in meters) separating the two indicated objects.",
        ),
        (
            TaskId::Sr04,
            "What is the future position of the object at ({x}, {y}) after {t} second?",
        ),
    ];
    for (id, text) in paper {
        assert_eq!(
            t.of(id).questions[0],
            Template::parse(text).unwrap(),
            "{id}"
        );
    }
}

#[test]
fn unknown_slot_is_an_error_at_load() {
    let (_tmp, r) = edited("SP-02", |v| {
        v["questions"][1] = "What is at <{camera}, {x1}, {y1}, {x2}, {y2}> in {colour}?".into()
    });
    let e = r.unwrap_err();
    assert!(
        e.contains("SP-02.json") && e.contains("questions[1]") && e.contains("slot {colour}"),
        "{e}"
    );
}

#[test]
fn missing_slot_is_an_error_at_load() {
    let (_tmp, r) = edited("SR-04", |v| {
        v["questions"][2] = "Where is the object at ({x}, {y}) later?".into()
    });
    let e = r.unwrap_err();
    assert!(
        e.contains("SR-04.json") && e.contains("slot {t} is missing"),
        "{e}"
    );
}

#[test]
fn missing_answer_form_is_an_error_at_load() {
    let (_tmp, r) = edited("SR-01", |v| {
        v["answers"].as_object_mut().unwrap().remove("none");
    });
    let e = r.unwrap_err();
    assert!(
        e.contains("SR-01.json") && e.contains("missing form \"none\""),
        "{e}"
    );
}

#[test]
fn malformed_templates_are_errors() {
    let (_tmp, r) = edited("SP-01", |v| {
        v["questions"][0] = "Is ({x}, {y} drivable? {".into()
    });
    assert!(r.unwrap_err().contains("unclosed slot"));
    let (_tmp, r) = edited("SP-01", |v| v["questions"] = serde_json::json!([]));
    assert!(r.unwrap_err().contains("needs at least one template"));
    let (_tmp, r) = edited("SP-01", |v| v["task"] = "SP-09".into());
    assert!(r.unwrap_err().contains("unknown task"));
    let tmp = tempfile::tempdir().unwrap();
    let e = Templates::load_dir(tmp.path()).unwrap_err().to_string();
    assert!(e.contains("SP-01.json"), "{e}");
}

#[test]
fn literal_braces_and_filling() {
    let t = Template::parse("{{literal}} ({x}, {y})").unwrap();
    assert_eq!(t.slots(), ["x", "y"]);
    let values =
        std::collections::BTreeMap::from([("x", "+1.0".to_string()), ("y", "-2.0".to_string())]);
    assert_eq!(t.fill(&values), "{literal} (+1.0, -2.0)");
}

//! The book and the README describe the product, never its development: no issue or stop
//! numbers, no development sessions, no "last time" or machine histories in the guide or the
//! reference. Dated measurements belong to the measurements appendix, which is left out.

use std::path::Path;

/// Phrases of a development log, lowercase; a `#` stands for a digit.
const HISTORY: [&str; 17] = [
    "issue #",
    "the issues'",
    "issues #",
    "issue n",
    "stop #",
    "last time",
    "previous session",
    "earlier session",
    "next session",
    "the machine was shared",
    "earlier code",
    "later code",
    "the previous default",
    "the issues were measured",
    "re-measured",
    "measured ####-",
    "used to be",
];

/// Whether `pattern` occurs in `line` (lowercase), `#` matching any digit, and the match not
/// inside a longer word.
fn occurs(line: &str, pattern: &str) -> bool {
    let l: Vec<char> = line.chars().collect();
    let p: Vec<char> = pattern.chars().collect();
    (0..l.len()).any(|i| {
        i + p.len() <= l.len()
            && (i == 0 || !l[i - 1].is_alphanumeric())
            && p.iter().zip(&l[i..]).all(|(pc, lc)| if *pc == '#' { lc.is_ascii_digit() } else { pc == lc })
            && l.get(i + p.len()).is_none_or(|c| !c.is_alphabetic() || pattern.ends_with('-'))
    })
}

/// Every line of `text` that reads as a development log, with the phrase.
fn history(text: &str) -> Vec<(usize, &'static str)> {
    let mut found = vec![];
    for (n, line) in text.lines().enumerate() {
        let lower = line.to_lowercase();
        for p in HISTORY {
            if occurs(&lower, p) {
                found.push((n + 1, p));
            }
        }
    }
    found
}

#[test]
fn the_word_list_catches_a_planted_history() {
    let planted = "The run behind issue 19's latest note\nas measured 2026-12-21 on the issues' machine\n\
                   fixed since stop 42, (the previous default) was worse\nA learning session stores its trials.";
    let found: Vec<&str> = history(planted).into_iter().map(|(_, p)| p).collect();
    assert_eq!(found, ["issue #", "the issues'", "measured ####-", "stop #", "the previous default"]);
    assert!(history("the device's session id; a learning session; this session's frames").is_empty());
}

#[test]
fn the_guide_and_the_reference_describe_the_product() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages = vec![root.join("README.md")];
    for entry in std::fs::read_dir(root.join("book/src")).unwrap() {
        let path = entry.unwrap().path();
        let appendix = path.file_name().is_some_and(|n| n == "measurements.md");
        if path.extension().is_some_and(|e| e == "md") && !appendix {
            pages.push(path);
        }
    }
    let mut wrong = vec![];
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for (line, phrase) in history(&text) {
            wrong.push(format!("{}:{line}: \"{phrase}\"", page.strip_prefix(root).unwrap().display()));
        }
    }
    assert!(
        wrong.is_empty(),
        "development history in the book (move it to the measurements appendix):\n{}",
        wrong.join("\n")
    );
}

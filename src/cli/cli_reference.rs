//! The command line as a Markdown reference, generated from clap's own description of it, so
//! the book's reference chapter cannot drift from the binary (a test compares the two).

use clap::{Arg, Command};
use std::fmt::Write;

/// Markdown for `cmd` and all its visible subcommands, depth first.
pub fn markdown(cmd: &mut Command) -> String {
    cmd.build();
    let mut out = String::from(
        "# Reference: the command line\n\n\
         Generated from the binary: `cargo run --release -- reference cli > book/src/reference-cli.md`\n\
         (`tests/cli_reference.rs` fails when this page and the binary disagree).\n",
    );
    section(cmd, cmd.get_name(), &mut out);
    out
}

fn section(cmd: &Command, path: &str, out: &mut String) {
    let _ = write!(out, "\n## `{path}`\n\n");
    if let Some(about) = cmd.get_long_about().or(cmd.get_about()) {
        let _ = writeln!(out, "{}\n", text(&about.to_string()));
    }
    let args: Vec<&Arg> = cmd.get_arguments().filter(|a| !a.is_hide_set() && !is_builtin(a)).collect();
    let subcommands: Vec<&Command> =
        cmd.get_subcommands().filter(|c| !c.is_hide_set() && c.get_name() != "help").collect();
    if !subcommands.is_empty() {
        let _ = writeln!(out, "| subcommand | what it does |\n|---|---|");
        for s in &subcommands {
            let about = s.get_about().map(|a| a.to_string()).unwrap_or_default();
            let _ = writeln!(out, "| `{}` | {} |", s.get_name(), cell(&about));
        }
    }
    if !args.is_empty() {
        if !subcommands.is_empty() {
            out.push('\n');
        }
        let _ = writeln!(out, "| argument | default | meaning |\n|---|---|---|");
        for a in &args {
            let _ = writeln!(out, "| `{}` | {} | {} |", name(a), default(a), cell(&help(a)));
        }
    }
    for s in subcommands {
        section(s, &format!("{path} {}", s.get_name()), out);
    }
}

fn is_builtin(a: &Arg) -> bool {
    matches!(a.get_id().as_str(), "help" | "version")
}

fn name(a: &Arg) -> String {
    let value = a.get_value_names().map(|v| v.iter().map(|n| format!("<{n}>")).collect::<Vec<_>>().join(" "));
    match (a.get_long(), value) {
        (Some(long), Some(v)) if a.get_num_args().is_none_or(|n| n.takes_values()) => format!("--{long} {v}"),
        (Some(long), _) if a.get_action().takes_values() => {
            format!("--{long} <{}>", a.get_id().as_str().to_uppercase())
        }
        (Some(long), _) => format!("--{long}"),
        (None, Some(v)) => v,
        (None, None) => format!("<{}>", a.get_id().as_str().to_uppercase()),
    }
}

fn default(a: &Arg) -> String {
    if !a.get_action().takes_values() {
        return "off".into();
    }
    let d: Vec<String> = a.get_default_values().iter().map(|v| v.to_string_lossy().into_owned()).collect();
    if d.is_empty() {
        if a.is_required_set() { "required".into() } else { "—".into() }
    } else {
        format!("`{}`", d.join(" "))
    }
}

fn help(a: &Arg) -> String {
    let text = a.get_long_help().or(a.get_help()).map(|h| one_paragraph(&h.to_string())).unwrap_or_default();
    let values: Vec<String> = a.get_possible_values().iter().map(|v| format!("`{}`", v.get_name())).collect();
    if values.is_empty() || !a.get_action().takes_values() {
        text
    } else {
        format!("{text} One of {}.", values.join(", "))
    }
}

/// Clap's help keeps the doc comments' line breaks; a table cell needs one line.
fn one_paragraph(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Prose for Markdown: `<out>` in a help text is a placeholder, not an HTML tag. Inside a
/// code span (between backticks) Markdown shows `<` as it is, so it is left alone there.
fn text(s: &str) -> String {
    let mut out = String::new();
    for (k, part) in one_paragraph(s).split('`').enumerate() {
        if k > 0 {
            out.push('`');
        }
        if k % 2 == 1 {
            out.push_str(part);
        } else {
            out.push_str(&part.replace('<', "&lt;").replace('>', "&gt;"));
        }
    }
    out
}

fn cell(s: &str) -> String {
    text(s).replace('|', "\\|")
}

#[cfg(test)]
mod tests {
    #[test]
    fn placeholders_are_escaped_in_prose_and_left_in_code_spans() {
        assert_eq!(
            super::text("in <session>/plots, or `<method>.strategy.json`"),
            "in &lt;session&gt;/plots, or `<method>.strategy.json`"
        );
    }
}

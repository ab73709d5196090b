//! The dependency rule of ARCHITECTURE.md, checked on the source: no import circle between the
//! library's top-level modules, and the lab is used by nothing in the library but itself.
//!
//! A module `a` uses `b` where a file under `src/a` (or `src/a.rs`) names `crate::b` — in a
//! `use`, a path, or a `use crate::{b, …}` group — outside comments. Test modules count too: a
//! stage's test that needs the lab belongs in the lab.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Where each top-level module names another: (user, used) → the first place, "file:line".
type Edges = BTreeMap<(String, String), String>;

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The library's top-level modules, as `src/lib.rs` declares them.
fn top_modules(src: &Path) -> BTreeSet<String> {
    let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
    lib.lines()
        .filter_map(|l| l.trim().strip_prefix("pub mod ").or_else(|| l.trim().strip_prefix("mod ")))
        .map(|l| l.trim_end_matches(';').trim().to_string())
        .collect()
}

/// The code of a line without its `//` comment (string contents are kept: paths in strings
/// are rare and then a false edge is seen, never a missed one).
fn code_of(line: &str) -> &str {
    let t = line.trim_start();
    if t.starts_with("//") {
        return "";
    }
    match line.find("//") {
        Some(i) if !line[..i].contains('"') => &line[..i],
        _ => line,
    }
}

/// The modules named by `crate::…` in `text`, with the line each is first named on.
fn crate_paths(text: &str) -> Vec<(String, usize)> {
    let mut found = Vec::new();
    // Joined with the line numbers kept, so that a `use crate::{…}` group over several lines
    // is read whole.
    let code: Vec<(usize, &str)> = text.lines().enumerate().map(|(i, l)| (i + 1, code_of(l))).collect();
    let joined: String = code.iter().map(|(_, l)| format!("{l}\n")).collect();
    let line_at = |offset: usize| joined[..offset].matches('\n').count() + 1;
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    let mut at = 0;
    while let Some(i) = joined[at..].find("crate::") {
        let start = at + i;
        at = start + "crate::".len();
        // `vip_review_crate::` or `$crate::` are not this crate's paths.
        if start > 0 && joined[..start].chars().next_back().is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        let rest = &joined[at..];
        if let Some(group) = rest.strip_prefix('{') {
            // Top-level items of the group: split at commas outside nested braces.
            let mut depth = 0;
            let mut item_start = true;
            for (k, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => item_start = true,
                    c if item_start && (c.is_alphanumeric() || c == '_') => {
                        item_start = false;
                        found.push((ident(&group[k..]), line_at(at + 1 + k)));
                    }
                    _ => {}
                }
            }
        } else {
            let name = ident(rest);
            if !name.is_empty() {
                found.push((name, line_at(start)));
            }
        }
    }
    found
}

fn edges(src: &Path) -> (BTreeSet<String>, Edges) {
    let tops = top_modules(src);
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut edges = Edges::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let first = rel.components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
        if !tops.contains(&first) {
            continue; // lib.rs, the binaries
        }
        let text = std::fs::read_to_string(&f).unwrap();
        assert!(!text.contains("super::super::"), "{}: name other modules by crate:: paths, not super::super::", f.display());
        for (used, line) in crate_paths(&text) {
            if used != first && tops.contains(&used) {
                edges.entry((first.clone(), used)).or_insert_with(|| format!("src/{}:{line}", rel.display()));
            }
        }
    }
    (tops, edges)
}

/// The strongly connected components of more than one module (Tarjan).
fn circles(nodes: &BTreeSet<String>, edges: &Edges) -> Vec<Vec<String>> {
    struct State<'a> {
        adj: BTreeMap<&'a str, Vec<&'a str>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on_stack: BTreeSet<&'a str>,
        next: usize,
        out: Vec<Vec<String>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a str) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.adj.get(v).cloned().unwrap_or_default() {
            if !s.index.contains_key(w) {
                visit(s, w);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if s.on_stack.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                comp.push(w.to_string());
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                s.out.push(comp);
            }
        }
    }
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges.keys() {
        adj.entry(a.as_str()).or_default().push(b.as_str());
    }
    let mut s =
        State { adj, index: BTreeMap::new(), low: BTreeMap::new(), stack: Vec::new(), on_stack: BTreeSet::new(), next: 0, out: Vec::new() };
    for v in nodes {
        if !s.index.contains_key(v.as_str()) {
            visit(&mut s, v.as_str());
        }
    }
    s.out
}

fn describe(comp: &[String], edges: &Edges) -> String {
    edges
        .iter()
        .filter(|((a, b), _)| comp.contains(a) && comp.contains(b))
        .map(|((a, b), at)| format!("  {a} -> {b} ({at})"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn no_import_circle_between_top_level_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (tops, edges) = edges(&src);
    assert!(tops.len() > 10 && tops.contains("review") && tops.contains("lab"), "{tops:?}");
    let found = circles(&tops, &edges);
    let text: Vec<String> = found.iter().map(|c| format!("{}:\n{}", c.join(" ↔ "), describe(c, &edges))).collect();
    assert!(found.is_empty(), "import circles between top-level modules:\n{}", text.join("\n"));
}

/// A module's code without its unit tests (the `#[cfg(test)] mod tests` at the end of a file).
fn without_tests(text: &str) -> &str {
    text.find("#[cfg(test)]\nmod tests").map_or(text, |i| &text[..i])
}

/// Within each top-level module that is a folder, its files name each other by `super::x` or
/// `crate::top::x`; their code (unit tests aside) has no circle either, so that shared pieces
/// (configs, helpers) are leaves.
#[test]
fn no_import_circle_between_the_files_of_a_stage() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut dirs: Vec<PathBuf> =
        std::fs::read_dir(&src).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir() && p.join("mod.rs").is_file()).collect();
    dirs.sort();
    let mut problems = Vec::new();
    for dir in dirs {
        let top = dir.file_name().unwrap().to_string_lossy().to_string();
        let mut files: Vec<PathBuf> =
            std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "rs")).collect();
        files.sort();
        let names: BTreeSet<String> =
            files.iter().map(|f| f.file_stem().unwrap().to_string_lossy().to_string()).filter(|n| n != "mod").collect();
        let mut edges = Edges::new();
        for f in &files {
            let me = f.file_stem().unwrap().to_string_lossy().to_string();
            let text = std::fs::read_to_string(f).unwrap();
            let code: String = without_tests(&text).lines().map(|l| format!("{}\n", code_of(l))).collect();
            for (k, line) in code.lines().enumerate() {
                for prefix in ["super::".to_string(), format!("crate::{top}::")] {
                    let mut rest = line;
                    while let Some(i) = rest.find(&prefix) {
                        rest = &rest[i + prefix.len()..];
                        let used: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                        if me != "mod" && used != me && names.contains(&used) {
                            edges
                                .entry((me.clone(), used))
                                .or_insert_with(|| format!("{}:{}", f.strip_prefix(&src).unwrap().display(), k + 1));
                        }
                    }
                }
            }
        }
        for c in circles(&names, &edges) {
            problems.push(format!("{top}: {}:\n{}", c.join(" ↔ "), describe(&c, &edges)));
        }
    }
    assert!(problems.is_empty(), "import circles between the files of a stage:\n{}", problems.join("\n"));
}

#[test]
fn nothing_in_the_library_uses_the_lab() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (_, edges) = edges(&src);
    let users: Vec<String> = edges.iter().filter(|((_, b), _)| b == "lab").map(|((a, _), at)| format!("{a} ({at})")).collect();
    assert!(users.is_empty(), "the lab is used by: {}", users.join(", "));
}

/// ARCHITECTURE.md's rule for the sinks and the stages: the report (and the stages) know
/// nothing of the review that calls them (a report that needs a review setting is handed it).
#[test]
fn the_report_and_the_stages_do_not_use_the_review() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (_, edges) = edges(&src);
    let users: Vec<String> = edges
        .iter()
        .filter(|((a, b), _)| b == "review" && ["report", "store", "ingest", "novelty", "track", "judge", "sink"].contains(&a.as_str()))
        .map(|((a, _), at)| format!("{a} ({at})"))
        .collect();
    assert!(users.is_empty(), "the review is used by: {}", users.join(", "));
}

/// The check itself sees the three ways a module is named, and a circle made of them.
#[test]
fn the_check_finds_a_circle_named_in_a_use_group_a_path_and_a_use() {
    let found = crate_paths(
        "use crate::{alpha::X, beta::{self, Y}};\n// crate::gamma is a comment\nfn f() { crate::delta::g(); }\nuse crate::epsilon;\n",
    );
    let names: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["alpha", "beta", "delta", "epsilon"]);
    assert_eq!(found[2].1, 3, "the line a path is on");
    let nodes: BTreeSet<String> = ["a", "b", "c", "d"].map(String::from).into();
    let mut edges = Edges::new();
    for (x, y) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        edges.insert((x.into(), y.into()), format!("src/{x}.rs:1"));
    }
    assert_eq!(circles(&nodes, &edges), vec![vec!["a".to_string(), "b".into(), "c".into()]]);
    edges.remove(&("c".to_string(), "a".to_string()));
    assert!(circles(&nodes, &edges).is_empty());
}

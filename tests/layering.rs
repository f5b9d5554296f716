//! The crate's layering, read from its source: every `crate::…`, `super::…` and `self::…`
//! path of the library (tests, comments and strings left out) must point to a top-level module
//! declared *before* the file's own in `src/lib.rs` (the data-path order of its map), and the
//! files of one folder must not form a cycle through each other's paths.
//!
//! A path through a folder's `mod.rs` re-export (`pub use child::Item`) counts as a path to
//! the child that defines the item, so a re-export does not hide an edge.

#![allow(clippy::expect_used)] // test code: a source that cannot be read is the failure report

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// One library source file: its module path (`["codec", "plan"]`; a `mod.rs` is its folder's
/// path) and its code with comments, strings and `#[cfg(test)]` modules removed.
struct Source {
    module: Vec<String>,
    is_folder_root: bool,
    code: String,
}

fn main_src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Blanks comments, string and char literals (keeping line structure), so that paths inside
/// them are not read as dependencies.
fn strip_comments_and_strings(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = String::with_capacity(s.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i..].starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
        } else if b[i] == b'r' && i + 1 < b.len() && (b[i + 1] == b'"' || b[i + 1] == b'#') {
            // Raw string r"…" or r#"…"#: skip to the matching close.
            let mut j = i + 1;
            let mut hashes = 0;
            while j < b.len() && b[j] == b'#' {
                hashes += 1;
                j += 1;
            }
            if j < b.len() && b[j] == b'"' {
                let close: Vec<u8> = std::iter::once(b'"')
                    .chain(std::iter::repeat_n(b'#', hashes))
                    .collect();
                j += 1;
                while j < b.len() && !b[j..].starts_with(&close) {
                    j += 1;
                }
                i = (j + close.len()).min(b.len());
                out.push_str("\"\"");
            } else {
                out.push('r');
                i += 1;
            }
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("\"\"");
        } else if b[i] == b'\'' && i + 2 < b.len() && (b[i + 2] == b'\'' || b[i + 1] == b'\\') {
            // A char literal ('x', '\n', '\''); lifetimes ('a) are left alone.
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                if b[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i += 1;
            out.push_str("' '");
        } else {
            let ch = s[i..].chars().next().unwrap_or(' ');
            out.push(ch);
            i += ch.len_utf8();
        }
    }
    out
}

/// Removes `#[cfg(test)]` items (test modules with a body); returns the code and the names of
/// test modules declared as files (`#[cfg(test)] mod sweep_tests;`).
fn strip_test_modules(code: &str) -> (String, Vec<String>) {
    let mut out = String::new();
    let mut test_files = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = &rest[at..];
        // The item runs to its first `;` (a declaration) or to the brace that closes its
        // first `{` (a body), whichever comes first.
        let semi = after.find(';');
        let brace = after.find('{');
        match (semi, brace) {
            (Some(s), b) if b.is_none_or(|b| s < b) => {
                let decl = &after[..s];
                if let Some(name) = decl.split_whitespace().last() {
                    test_files.push(name.to_string());
                }
                rest = &after[s + 1..];
            }
            (_, Some(b)) => {
                let mut depth = 0usize;
                let mut end = after.len();
                for (k, c) in after[b..].char_indices() {
                    match c {
                        '{' => depth += 1,
                        '}' => {
                            depth -= 1;
                            if depth == 0 {
                                end = b + k + 1;
                                break;
                            }
                        }
                        _ => {}
                    }
                }
                rest = &after[end..];
            }
            _ => rest = "",
        }
    }
    out.push_str(rest);
    (out, test_files)
}

fn collect(dir: &Path, module: &[String], out: &mut Vec<Source>, skip: &BTreeSet<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir)
        .expect("read src dir")
        .map(|e| e.expect("dir entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if skip.contains(&path) {
            continue;
        }
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .expect("utf-8 file name")
            .to_string();
        if path.is_dir() {
            let mut m = module.to_vec();
            m.push(name);
            collect(&path, &m, out, skip);
        } else if path.extension().is_some_and(|e| e == "rs") {
            let text = fs::read_to_string(&path).expect("read source");
            let (code, _) = strip_test_modules(&strip_comments_and_strings(&text));
            let is_folder_root = name == "mod";
            let mut m = module.to_vec();
            if !is_folder_root {
                m.push(name);
            }
            out.push(Source {
                module: m,
                is_folder_root,
                code,
            });
        }
    }
}

/// The library's sources: everything under `src/` but the binaries (`main.rs`,
/// `bin/`; the front end `cli/` is read), `lib.rs` itself and test modules kept in files of their own.
fn library_sources() -> Vec<Source> {
    let src = main_src();
    let mut skip: BTreeSet<PathBuf> = ["main.rs", "lib.rs", "bin"]
        .iter()
        .map(|p| src.join(p))
        .collect();
    // Test modules declared as files.
    for entry in walk(&src) {
        let text = fs::read_to_string(&entry).expect("read source");
        let (_, test_files) = strip_test_modules(&strip_comments_and_strings(&text));
        let dir = if entry.file_name().is_some_and(|n| n == "mod.rs") {
            entry.parent().expect("parent").to_path_buf()
        } else {
            entry.with_extension("")
        };
        for t in test_files {
            skip.insert(dir.join(format!("{t}.rs")));
            skip.insert(entry.parent().expect("parent").join(format!("{t}.rs")));
        }
    }
    let mut out = Vec::new();
    collect(&src, &[], &mut out, &skip);
    out
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in fs::read_dir(dir).expect("read dir") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
    out
}

/// Top-level modules in the order `src/lib.rs` declares them (`cli`, the binaries' front end,
/// is left out with them).
fn declared_order() -> Vec<String> {
    let lib = fs::read_to_string(main_src().join("lib.rs")).expect("read lib.rs");
    let code = strip_comments_and_strings(&lib);
    // Each layer is declared twice (`pub(crate)`, and `pub` with the test kit): the first
    // declaration of a name gives its place.
    let mut seen = BTreeSet::new();
    code.lines()
        .filter_map(|l| {
            let l = l.trim();
            let l = l
                .strip_prefix("pub(crate) mod ")
                .or_else(|| l.strip_prefix("pub mod "))
                .or_else(|| l.strip_prefix("mod "))?;
            l.strip_suffix(';').map(|n| n.trim().to_string())
        })
        .filter(|n| seen.insert(n.clone()))
        .collect()
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// Every path of the code that starts at `crate`, `super` or `self`, with `use` groups
/// (`use crate::a::{b, c::d}`) expanded, as segment lists.
fn paths(code: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let chars: Vec<char> = code.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let start_ok = i == 0 || !(is_ident(chars[i - 1]) || chars[i - 1] == ':');
        if start_ok && chars[i].is_ascii_alphabetic() {
            let mut j = i;
            while j < chars.len() && is_ident(chars[j]) {
                j += 1;
            }
            let word: String = chars[i..j].iter().collect();
            if matches!(word.as_str(), "crate" | "super" | "self")
                && chars.get(j) == Some(&':')
                && chars.get(j + 1) == Some(&':')
            {
                let (list, end) = parse_tree(&chars, j + 2, vec![word]);
                out.extend(list);
                i = end;
                continue;
            }
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Parses the rest of a path after `prefix::` — segments and `{…}` groups — returning every
/// full path and the index after it.
fn parse_tree(c: &[char], mut i: usize, prefix: Vec<String>) -> (Vec<Vec<String>>, usize) {
    let skip_ws = |i: &mut usize| {
        while *i < c.len() && c[*i].is_whitespace() {
            *i += 1;
        }
    };
    let mut path = prefix;
    loop {
        skip_ws(&mut i);
        if i < c.len() && c[i] == '{' {
            i += 1;
            let mut all = Vec::new();
            loop {
                skip_ws(&mut i);
                if i >= c.len() {
                    return (all, i);
                }
                if c[i] == '}' {
                    return (all, i + 1);
                }
                if c[i] == ',' {
                    i += 1;
                    continue;
                }
                let (sub, end) = parse_tree(c, i, path.clone());
                all.extend(sub);
                if end == i {
                    i += 1;
                } else {
                    i = end;
                }
                // Skip an `as name` rename.
                skip_ws(&mut i);
                if c[i..].starts_with(&['a', 's', ' ']) {
                    i += 3;
                    skip_ws(&mut i);
                    while i < c.len() && is_ident(c[i]) {
                        i += 1;
                    }
                }
            }
        }
        let s = i;
        while i < c.len() && is_ident(c[i]) {
            i += 1;
        }
        if s == i {
            // `*` or the end of the path.
            if i < c.len() && c[i] == '*' {
                i += 1;
            }
            return (vec![path], i);
        }
        path.push(c[s..i].iter().collect());
        if c.get(i) == Some(&':') && c.get(i + 1) == Some(&':') {
            i += 2;
        } else {
            return (vec![path], i);
        }
    }
}

/// `pub use child::Name` / `pub use child::{A, B}` re-exports of each folder root:
/// (folder, item name) → the child module that defines it.
fn reexports(
    sources: &[Source],
    modules: &BTreeSet<Vec<String>>,
) -> BTreeMap<(Vec<String>, String), String> {
    let mut map = BTreeMap::new();
    for s in sources.iter().filter(|s| s.is_folder_root) {
        for stmt in s.code.split(';') {
            let t = stmt.trim();
            let Some(rest) = t
                .strip_prefix("pub use ")
                .or_else(|| t.strip_prefix("pub(crate) use "))
            else {
                continue;
            };
            let rest = rest.strip_prefix("self::").unwrap_or(rest);
            let chars: Vec<char> = rest.chars().collect();
            let (list, _) = parse_tree(&chars, 0, Vec::new());
            for p in list {
                if p.len() >= 2 {
                    let mut child = s.module.clone();
                    child.push(p[0].clone());
                    if modules.contains(&child) {
                        map.insert((s.module.clone(), p[p.len() - 1].clone()), p[0].clone());
                    }
                }
            }
        }
    }
    map
}

/// The module a path names, resolved against the file's module: the longest prefix that is a
/// module of the crate, followed through one folder re-export.
fn resolve(
    from: &Source,
    path: &[String],
    modules: &BTreeSet<Vec<String>>,
    reexp: &BTreeMap<(Vec<String>, String), String>,
) -> Option<Vec<String>> {
    // The module `self` is: the file's module (a folder root's is its folder).
    let mut base: Vec<String> = from.module.clone();
    let mut k = 0;
    match path.first().map(String::as_str) {
        Some("crate") => {
            base.clear();
            k = 1;
        }
        _ => {
            while k < path.len() && (path[k] == "super" || path[k] == "self") {
                if path[k] == "super" {
                    base.pop()?;
                }
                k += 1;
            }
        }
    }
    let mut target = base;
    while k < path.len() {
        let mut next = target.clone();
        next.push(path[k].clone());
        if modules.contains(&next) {
            target = next;
            k += 1;
        } else {
            if let Some(child) = reexp.get(&(target.clone(), path[k].clone())) {
                target.push(child.clone());
            }
            break;
        }
    }
    Some(target)
}

struct Graph {
    /// Top-level imports that run back up: (from file module, to module).
    upward: Vec<String>,
    /// Per folder: edges between its children.
    folder_edges: BTreeMap<Vec<String>, BTreeSet<(String, String)>>,
}

fn graph() -> Graph {
    let sources = library_sources();
    let order = declared_order();
    let rank: BTreeMap<&str, usize> = order
        .iter()
        .enumerate()
        .map(|(i, m)| (m.as_str(), i))
        .collect();
    let modules: BTreeSet<Vec<String>> = sources
        .iter()
        .flat_map(|s| (1..=s.module.len()).map(|n| s.module[..n].to_vec()))
        .collect();
    let reexp = reexports(&sources, &modules);
    let mut upward = Vec::new();
    let mut folder_edges: BTreeMap<Vec<String>, BTreeSet<(String, String)>> = BTreeMap::new();
    for s in &sources {
        for p in paths(&s.code) {
            let Some(t) = resolve(s, &p, &modules, &reexp) else {
                continue;
            };
            let common = s.module.iter().zip(&t).take_while(|(a, b)| a == b).count();
            if common == 0 {
                let (Some(from), Some(to)) = (s.module.first(), t.first()) else {
                    continue;
                };
                let (rf, rt) = (rank.get(from.as_str()), rank.get(to.as_str()));
                match (rf, rt) {
                    (Some(rf), Some(rt)) if rt > rf => upward.push(format!(
                        "{} uses {} ({}), declared after it in lib.rs",
                        s.module.join("::"),
                        t.join("::"),
                        p.join("::")
                    )),
                    (Some(_), Some(_)) => {}
                    _ => upward.push(format!(
                        "{}: {} is not a module declared in lib.rs",
                        s.module.join("::"),
                        t.join("::")
                    )),
                }
            } else if common < s.module.len() && common < t.len() {
                folder_edges
                    .entry(s.module[..common].to_vec())
                    .or_default()
                    .insert((s.module[common].clone(), t[common].clone()));
            }
        }
    }
    upward.sort();
    upward.dedup();
    Graph {
        upward,
        folder_edges,
    }
}

/// A cycle among `edges`, as the list of its nodes, if there is one.
fn find_cycle(edges: &BTreeSet<(String, String)>) -> Option<Vec<String>> {
    let mut adj: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (a, b) in edges {
        adj.entry(a).or_default().push(b);
    }
    fn dfs<'a>(
        n: &'a str,
        adj: &BTreeMap<&'a str, Vec<&'a str>>,
        state: &mut BTreeMap<&'a str, u8>,
        stack: &mut Vec<&'a str>,
    ) -> Option<Vec<String>> {
        state.insert(n, 1);
        stack.push(n);
        for &m in adj.get(n).map(Vec::as_slice).unwrap_or(&[]) {
            match state.get(m) {
                Some(1) => {
                    let at = stack.iter().position(|&x| x == m).unwrap_or(0);
                    let mut cyc: Vec<String> = stack[at..].iter().map(|s| s.to_string()).collect();
                    cyc.push(m.to_string());
                    return Some(cyc);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = dfs(m, adj, state, stack) {
                        return Some(c);
                    }
                }
            }
        }
        stack.pop();
        state.insert(n, 2);
        None
    }
    let mut state = BTreeMap::new();
    for &n in adj.keys() {
        if !state.contains_key(n) {
            if let Some(c) = dfs(n, &adj, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

#[test]
fn top_level_modules_only_use_modules_declared_before_them() {
    let g = graph();
    assert!(
        g.upward.is_empty(),
        "imports that run back up the data path (src/lib.rs order):\n  {}",
        g.upward.join("\n  ")
    );
}

#[test]
fn no_cycle_between_the_files_of_one_folder() {
    let g = graph();
    let cycles: Vec<String> = g
        .folder_edges
        .iter()
        .filter_map(|(folder, edges)| {
            find_cycle(edges).map(|c| format!("src/{}/: {}", folder.join("/"), c.join(" → ")))
        })
        .collect();
    assert!(
        cycles.is_empty(),
        "cycles between files:\n  {}",
        cycles.join("\n  ")
    );
}

#[test]
fn the_reader_sees_known_edges() {
    // The checker itself: paths in comments, strings and test modules do not count; a `use`
    // group and a re-export through a folder root do.
    let code = strip_test_modules(&strip_comments_and_strings(
        "// crate::service::x\nuse crate::codec::{plan::Plan, CanFrame};\nlet s = \"crate::app\";\n\
         #[cfg(test)]\nmod tests { use crate::tools::dump; }\nfn f() { super::mux::go() }",
    ))
    .0;
    let p = paths(&code);
    let joined: Vec<String> = p.iter().map(|p| p.join("::")).collect();
    assert_eq!(
        joined,
        vec![
            "crate::codec::plan::Plan",
            "crate::codec::CanFrame",
            "super::mux::go"
        ]
    );
    let mut cyc = BTreeSet::new();
    cyc.insert(("a".to_string(), "b".to_string()));
    assert!(find_cycle(&cyc).is_none());
    cyc.insert(("b".to_string(), "a".to_string()));
    assert!(find_cycle(&cyc).is_some());
    // The real crate has folders with edges, so the folder check looks at something.
    assert!(
        graph()
            .folder_edges
            .values()
            .map(BTreeSet::len)
            .sum::<usize>()
            > 20
    );
}

//! The documentation against the code: README.md and every page of docs/ must say only what the
//! daemon, its clients and the workspace accept.
//!
//! - **TOML blocks.** Every ```toml block is parsed with the daemon's own loader
//!   (`umbrad::config::Config::parse`), as a file in `config/` (where `config/umbrad.toml` is, so
//!   that the shipped rigs resolve as they do from there). A block may be a whole configuration
//!   or a fragment of one: a fragment is a configuration too, every section it leaves out at its
//!   defaults, so a misspelled key or an invalid value fails here as it fails the daemon. An
//!   HTML comment on the line before the fence says when a block is something else:
//!   - `<!-- docs-test: config over TOML -->`: a fragment that is valid only beside other
//!     settings (a camera that observes another); it is laid over the one line of TOML first.
//!   - `<!-- docs-test: rig over PATH -->`: a rig file (what a `[[camera]]`'s `rig` names, not a
//!     daemon configuration), parsed with the rig loader (`umbrad::laser::rig::Rig::parse`)
//!     laid over the repository's rig file PATH.
//!   - `<!-- docs-test: skip: WHY -->`: not checked; WHY must say what the block is.
//!
//!   Laying over merges tables key by key; in an array of tables an entry whose `id` the base
//!   has replaces that entry, any other is appended. `config/scenarios/README.md` is not read
//!   here: its TOML blocks are scenario files, which `umbra-sim`'s own tests parse
//!   (`readme_examples_parse` in `clients/sim/src/scenario.rs`).
//! - **Command lines.** Every line of a ```sh, ```bash, ```shell or ```console block (and every
//!   `ExecStart=` of an ```ini block) that runs `umbrad`, `umbractl` or `umbra-sim` — by name,
//!   by path (`target/release/umbrad`), after `sudo`, or as `cargo run -p X --` — is checked
//!   against the built binary's `--help`: each subcommand must exist, each `--long` option
//!   must be listed by the `--help` of the subcommand it is given to, and each value of an
//!   argument with possible values must be one of them. `cargo bench -p P --bench B`,
//!   `cargo test -p P --test T` and `cargo run -p P --example E` must name a target of package
//!   P, and the options after a bench's `--` must be ones its source reads.
//! - **Links.** Every relative link must lead to a file of the repository, and its `#anchor` to a
//!   heading of that page.
//!
//! Every failure names the file, the line and what is wrong. The binaries are the workspace's
//! own, next to this test's executable: `cargo test --workspace` builds them; alone, this test
//! needs `cargo build -p umbrad -p umbractl -p umbra-sim` first.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::rc::Rc;

use pulldown_cmark::{CodeBlockKind, Event, Parser, Tag, TagEnd};

/// The repository's root (this crate is `tests/`).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The pages checked: README.md and docs/*.md, repository-relative, in name order.
fn pages() -> Vec<PathBuf> {
    let mut pages = vec![PathBuf::from("README.md")];
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| Path::new("docs").join(p.file_name().expect("a file name")))
        .collect();
    docs.sort();
    pages.extend(docs);
    pages
}

/// A fenced code block of a page.
struct Block {
    /// The word after the fence (`toml`, `sh`, ...), empty when none.
    lang: String,
    /// The line of the opening fence, from 1.
    fence_line: usize,
    /// The block's text.
    text: String,
    /// The `docs-test:` marker on the line before the fence, without the comment's delimiters.
    marker: Option<String>,
}

/// A page: its text, its code blocks, its links and its headings' anchors.
struct Page {
    path: PathBuf,
    blocks: Vec<Block>,
    /// Link destinations with their lines.
    links: Vec<(usize, String)>,
    anchors: BTreeSet<String>,
    /// `docs-test:` markers with their lines (each must stand before a TOML block).
    markers: Vec<(usize, String)>,
    /// Inline code spans with their lines.
    spans: Vec<(usize, String)>,
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset].matches('\n').count() + 1
}

/// GitHub's anchor of a heading: lower case, letters, digits, `-` and `_` kept, spaces to `-`,
/// everything else dropped; a repeated anchor gets `-1`, `-2`, ...
fn slug(heading: &str) -> String {
    heading
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

fn marker_of(line: &str) -> Option<String> {
    let inner = line
        .trim()
        .strip_prefix("<!--")?
        .strip_suffix("-->")?
        .trim();
    Some(inner.strip_prefix("docs-test:")?.trim().to_string())
}

fn read_page(path: &Path) -> Page {
    let text = std::fs::read_to_string(root().join(path))
        .unwrap_or_else(|e| panic!("{}: cannot read: {e}", path.display()));
    let lines: Vec<&str> = text.lines().collect();
    let mut page = Page {
        path: path.to_path_buf(),
        blocks: Vec::new(),
        links: Vec::new(),
        anchors: BTreeSet::new(),
        markers: Vec::new(),
        spans: Vec::new(),
    };
    for (i, line) in lines.iter().enumerate() {
        if let Some(marker) = marker_of(line) {
            page.markers.push((i + 1, marker));
        }
    }
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut heading: Option<String> = None;
    let mut code: Option<Block> = None;
    for (event, range) in Parser::new(&text).into_offset_iter() {
        match event {
            Event::Start(Tag::CodeBlock(CodeBlockKind::Fenced(info))) => {
                let fence_line = line_of(&text, range.start);
                let marker = fence_line
                    .checked_sub(2)
                    .and_then(|i| lines.get(i))
                    .and_then(|l| marker_of(l));
                code = Some(Block {
                    lang: info.split([' ', ',']).next().unwrap_or("").to_string(),
                    fence_line,
                    text: String::new(),
                    marker,
                });
            }
            Event::End(TagEnd::CodeBlock) => {
                if let Some(block) = code.take() {
                    page.blocks.push(block);
                }
            }
            Event::Code(t) if code.is_none() && heading.is_none() => {
                page.spans
                    .push((line_of(&text, range.start), t.to_string()));
            }
            Event::Text(t) | Event::Code(t) => {
                if let Some(block) = &mut code {
                    block.text.push_str(&t);
                } else if let Some(h) = &mut heading {
                    h.push_str(&t);
                }
            }
            Event::Start(Tag::Heading { .. }) => heading = Some(String::new()),
            Event::End(TagEnd::Heading(_)) => {
                let base = slug(&heading.take().unwrap_or_default());
                let n = seen.entry(base.clone()).or_insert(0);
                page.anchors
                    .insert(if *n == 0 { base } else { format!("{base}-{n}") });
                *n += 1;
            }
            Event::Start(Tag::Link { dest_url, .. })
            | Event::Start(Tag::Image { dest_url, .. }) => {
                page.links
                    .push((line_of(&text, range.start), dest_url.to_string()));
            }
            _ => {}
        }
    }
    page
}

// ---------------------------------------------------------------------------------------------
// TOML blocks

/// Lays `top` over `base`: tables merge key by key; in an array of tables an entry with the `id`
/// of a base entry replaces it, any other is appended; any other value replaces the base's.
fn lay_over(base: &mut toml::Value, top: toml::Value) {
    match (base, top) {
        (toml::Value::Table(b), toml::Value::Table(t)) => {
            for (k, v) in t {
                match b.get_mut(&k) {
                    Some(existing) => lay_over(existing, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (toml::Value::Array(b), toml::Value::Array(t))
            if t.iter().all(toml::Value::is_table) && b.iter().all(toml::Value::is_table) =>
        {
            for entry in t {
                let id = entry.get("id").cloned();
                match b
                    .iter_mut()
                    .find(|e| id.is_some() && e.get("id") == id.as_ref())
                {
                    Some(existing) => *existing = entry,
                    None => b.push(entry),
                }
            }
        }
        (b, t) => *b = t,
    }
}

/// The line of the block that an error message's key is on, when it can be found: the last
/// part of a `a.b.c:` key path, or the field an "unknown field `x`" names.
fn line_of_key(block: &str, message: &str) -> Option<usize> {
    let key = if let Some(rest) = message.split("unknown field `").nth(1) {
        rest.split('`').next()?.to_string()
    } else {
        let path = message.split(':').next()?;
        path.rsplit('.')
            .find(|p| p.parse::<usize>().is_err())?
            .to_string()
    };
    block.lines().position(|l| {
        let l = l.trim_start();
        l.strip_prefix(key.as_str())
            .is_some_and(|r| r.trim_start().starts_with('='))
            || l.contains(&format!("{key} ="))
            || l.trim_matches(['[', ']']) == key
    })
}

/// What a TOML block is, from its marker.
enum TomlKind {
    Config { base: Option<String> },
    Rig { base: PathBuf },
    Skip,
}

fn toml_kind(marker: Option<&str>) -> Result<TomlKind, String> {
    let Some(marker) = marker else {
        return Ok(TomlKind::Config { base: None });
    };
    if let Some(why) = marker.strip_prefix("skip:") {
        return if why.trim().len() >= 10 {
            Ok(TomlKind::Skip)
        } else {
            Err(format!("`{marker}`: a skipped block must say what it is"))
        };
    }
    if let Some(base) = marker.strip_prefix("config over ") {
        return Ok(TomlKind::Config {
            base: Some(base.trim().to_string()),
        });
    }
    if let Some(base) = marker.strip_prefix("rig over ") {
        return Ok(TomlKind::Rig {
            base: PathBuf::from(base.trim()),
        });
    }
    Err(format!(
        "`{marker}`: not a docs-test marker (`config over TOML`, `rig over PATH`, `skip: WHY`)"
    ))
}

/// Checks one TOML block: `Err` says what is wrong, with the page's line.
fn check_toml(page: &Path, block: &Block) -> Result<(), String> {
    let at = |line: usize| format!("{}:{line}", page.display());
    let first = block.fence_line + 1;
    let kind = toml_kind(block.marker.as_deref())
        .map_err(|e| format!("{}: {e}", at(block.fence_line - 1)))?;
    let config_dir = root().join("config");
    let file = PathBuf::from(format!("{}:{}", page.display(), block.fence_line));
    match kind {
        TomlKind::Skip => Ok(()),
        TomlKind::Config { base: None } => {
            umbrad::config::Config::parse(&block.text, &file, &config_dir)
                .map(drop)
                .map_err(|e| {
                    let line = e.position.map_or(block.fence_line, |(l, _)| first + l - 1);
                    format!(
                        "{}: this daemon configuration does not load: {}",
                        at(line),
                        e.message
                    )
                })
        }
        TomlKind::Config { base: Some(base) } => {
            let mut merged: toml::Value = toml::from_str(&base).map_err(|e| {
                format!(
                    "{}: the marker's TOML does not parse: {e}",
                    at(block.fence_line - 1)
                )
            })?;
            let top: toml::Value = toml::from_str(&block.text).map_err(|e| {
                let line = e.span().map_or(block.fence_line, |s| {
                    first + line_of(&block.text, s.start) - 1
                });
                format!("{}: not TOML: {}", at(line), e.message())
            })?;
            lay_over(&mut merged, top);
            let text = toml::to_string(&merged).expect("a TOML value serialises");
            umbrad::config::Config::parse(&text, &file, &config_dir)
                .map(drop)
                .map_err(|e| {
                    let line = line_of_key(&block.text, &e.message)
                        .map_or(block.fence_line, |l| first + l);
                    format!(
                        "{}: this daemon configuration (laid over `{base}`) does not load: {}",
                        at(line),
                        e.message
                    )
                })
        }
        TomlKind::Rig { base } => {
            let base_text = std::fs::read_to_string(root().join(&base)).map_err(|e| {
                format!(
                    "{}: the marker's rig {}: {e}",
                    at(block.fence_line - 1),
                    base.display()
                )
            })?;
            let mut merged: toml::Value = toml::from_str(&base_text).expect("the base rig is TOML");
            let top: toml::Value = toml::from_str(&block.text).map_err(|e| {
                let line = e.span().map_or(block.fence_line, |s| {
                    first + line_of(&block.text, s.start) - 1
                });
                format!("{}: not TOML: {}", at(line), e.message())
            })?;
            lay_over(&mut merged, top);
            let text = toml::to_string(&merged).expect("a TOML value serialises");
            umbrad::laser::rig::Rig::parse(&text, &file.display().to_string())
                .map(drop)
                .map_err(|e| {
                    let message = e.to_string();
                    let line =
                        line_of_key(&block.text, &message).map_or(block.fence_line, |l| first + l);
                    format!(
                        "{}: this rig (laid over {}) does not load: {message}",
                        at(line),
                        base.display()
                    )
                })
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Command lines

/// What one binary's `--help` says at one subcommand path.
struct Help {
    /// Options (`--long` and `-s`): whether each takes a value, and its possible values (empty:
    /// any).
    options: BTreeMap<String, (bool, Vec<String>)>,
    subcommands: BTreeSet<String>,
    /// Positional arguments, in order, each with its possible values (empty: any).
    positionals: Vec<(String, Vec<String>)>,
}

/// The values of a `[possible values: a, b]` in a line of help.
fn possible_values(line: &str) -> Option<Vec<String>> {
    let list = line.split("[possible values: ").nth(1)?.split(']').next()?;
    Some(list.split(", ").map(str::to_string).collect())
}

/// Reads clap's help, short (`-h`: one line per entry) or long (`--help`: each entry's
/// description on the lines under it, indented further).
fn parse_help(text: &str) -> Help {
    let mut help = Help {
        options: BTreeMap::new(),
        subcommands: BTreeSet::new(),
        positionals: Vec::new(),
    };
    let mut section = "";
    // The options of the entry being read (one for each of its names), for its possible values.
    let mut entry_options: Vec<String> = Vec::new();
    for line in text.lines() {
        if !line.starts_with(' ') && line.ends_with(':') {
            section = line;
            entry_options.clear();
            continue;
        }
        let indent = line.len() - line.trim_start().len();
        let trimmed = line.trim_start();
        let is_entry = indent > 0 && indent < 8 && !trimmed.is_empty();
        match section {
            "Commands:" if is_entry => {
                if let Some(name) = trimmed.split_whitespace().next() {
                    if name != "help" {
                        help.subcommands.insert(name.to_string());
                    }
                }
            }
            "Options:" if is_entry && trimmed.starts_with('-') => {
                let spec = trimmed.split("  ").next().unwrap_or(trimmed);
                let takes_value = spec.contains('<');
                entry_options.clear();
                for part in spec.split(", ") {
                    let name = part.split([' ', '=']).next().unwrap_or("");
                    let named = name.len() >= 2
                        && name[1..].starts_with(|c: char| c == '-' || c.is_ascii_alphanumeric());
                    if named {
                        help.options
                            .insert(name.to_string(), (takes_value, Vec::new()));
                        entry_options.push(name.to_string());
                    }
                }
                if let Some(values) = possible_values(trimmed) {
                    for name in &entry_options {
                        help.options.get_mut(name).expect("inserted").1 = values.clone();
                    }
                }
            }
            "Options:" => {
                // Under an option of the long help: `- value: what it means`, or a
                // `[possible values: ...]` line.
                let values = possible_values(trimmed).or_else(|| {
                    let value = trimmed.strip_prefix("- ")?.split(':').next()?;
                    Some(vec![value.trim().to_string()])
                });
                for name in &entry_options {
                    if let Some(values) = &values {
                        help.options
                            .get_mut(name)
                            .expect("inserted")
                            .1
                            .extend(values.iter().cloned());
                    }
                }
            }
            "Arguments:" if is_entry => {
                let name = trimmed.split_whitespace().next().unwrap_or("").to_string();
                let values = possible_values(trimmed).unwrap_or_default();
                help.positionals.push((name, values));
            }
            "Arguments:" => {
                if let (Some(values), Some(last)) =
                    (possible_values(trimmed), help.positionals.last_mut())
                {
                    last.1 = values;
                }
            }
            _ => {}
        }
    }
    help
}

/// The `--help` of the binaries, by binary and subcommand path, asked once each.
#[derive(Default)]
struct Helps {
    cache: HashMap<(String, Vec<String>), Option<Rc<Help>>>,
}

impl Helps {
    fn get(&mut self, bin: &str, path: &[String]) -> Option<Rc<Help>> {
        self.cache
            .entry((bin.to_string(), path.to_vec()))
            .or_insert_with(|| {
                let out = Command::new(umbra_tests::binary(bin))
                    .args(path)
                    .arg("--help")
                    .output()
                    .unwrap_or_else(|e| panic!("{bin} --help: {e}"));
                out.status
                    .success()
                    .then(|| Rc::new(parse_help(&String::from_utf8_lossy(&out.stdout))))
            })
            .clone()
    }
}

const BINARIES: [&str; 3] = ["umbrad", "umbractl", "umbra-sim"];

/// Splits a shell line into simple commands of words: quotes kept together, `#` comments and
/// redirections dropped, `&&`, `||`, `;` and `|` separating commands except inside the `[...]`
/// of a usage line, where brackets, `|` and `...` are only notation.
fn simple_commands(line: &str) -> Vec<Vec<String>> {
    let mut commands = vec![Vec::new()];
    let mut word = String::new();
    let mut in_word = false;
    let mut quote: Option<char> = None;
    let mut depth = 0usize;
    let mut chars = line.chars().peekable();
    let end_word = |word: &mut String, in_word: &mut bool, commands: &mut Vec<Vec<String>>| {
        if *in_word {
            let cmd = commands.last_mut().expect("a command");
            cmd.push(std::mem::take(word));
            *in_word = false;
        }
    };
    while let Some(c) = chars.next() {
        if let Some(q) = quote {
            if c == q {
                quote = None;
            } else {
                word.push(c);
            }
            continue;
        }
        match c {
            '\'' | '"' => {
                quote = Some(c);
                in_word = true;
            }
            '#' if !in_word => break,
            ' ' | '\t' => end_word(&mut word, &mut in_word, &mut commands),
            '[' if !in_word || word.is_empty() => {
                depth += 1;
            }
            ']' if depth > 0 => {
                depth -= 1;
                end_word(&mut word, &mut in_word, &mut commands);
            }
            '|' if depth > 0 => end_word(&mut word, &mut in_word, &mut commands),
            '&' | '|' | ';' => {
                end_word(&mut word, &mut in_word, &mut commands);
                if matches!(chars.peek(), Some('&') | Some('|')) {
                    chars.next();
                }
                commands.push(Vec::new());
            }
            _ => {
                word.push(c);
                in_word = true;
            }
        }
    }
    end_word(&mut word, &mut in_word, &mut commands);
    // Redirections: `> FILE`, `2>FILE`, `< FILE`.
    commands
        .into_iter()
        .map(|words| {
            let mut kept = Vec::new();
            let mut skip = false;
            for w in words {
                if skip {
                    skip = false;
                } else if w
                    .trim_start_matches(|c: char| c.is_ascii_digit())
                    .starts_with(['>', '<'])
                {
                    skip = w
                        .trim_start_matches(|c: char| {
                            c.is_ascii_digit() || c == '>' || c == '<' || c == '&'
                        })
                        .is_empty();
                } else if w != "..." {
                    kept.push(w.trim_end_matches("...").to_string());
                }
            }
            kept
        })
        .filter(|w| !w.is_empty())
        .collect()
}

/// The logical lines of a shell block with their page lines: `\` continuations joined, and a
/// usage line's indented `[...]` continuation joined to it; in a console block only the `$ `
/// lines.
fn shell_lines(block: &Block) -> Vec<(usize, String)> {
    let mut out: Vec<(usize, String)> = Vec::new();
    let mut continued = false;
    for (i, raw) in block.text.lines().enumerate() {
        let line_no = block.fence_line + 1 + i;
        let mut line = raw.to_string();
        if block.lang == "console" && !continued {
            match raw.trim_start().strip_prefix("$ ") {
                Some(cmd) => line = cmd.to_string(),
                None => continue,
            }
        }
        let joins = continued || (raw.starts_with(' ') && raw.trim_start().starts_with('['));
        continued = line.trim_end().ends_with('\\');
        let line = line.trim_end().trim_end_matches('\\').to_string();
        match out.last_mut() {
            Some((_, last)) if joins => {
                last.push(' ');
                last.push_str(&line);
            }
            _ => out.push((line_no, line)),
        }
    }
    out
}

/// The workspace's packages: name -> directory.
fn packages() -> BTreeMap<String, PathBuf> {
    let manifest: toml::Value = toml::from_str(
        &std::fs::read_to_string(root().join("Cargo.toml")).expect("the workspace's Cargo.toml"),
    )
    .expect("Cargo.toml is TOML");
    let members = manifest["workspace"]["members"]
        .as_array()
        .expect("workspace members");
    members
        .iter()
        .map(|m| {
            let dir = root().join(m.as_str().expect("a member path"));
            let own: toml::Value = toml::from_str(
                &std::fs::read_to_string(dir.join("Cargo.toml")).expect("a member's Cargo.toml"),
            )
            .expect("a member's Cargo.toml is TOML");
            let name = own["package"]["name"]
                .as_str()
                .expect("a package name")
                .to_string();
            (name, dir)
        })
        .collect()
}

/// The source file of a package's target of one kind (`bench`, `test`, `example`), when the
/// package has one of that name: declared in its Cargo.toml, or found where cargo looks.
fn target_source(dir: &Path, kind: &str, name: &str) -> Option<PathBuf> {
    let own: toml::Value =
        toml::from_str(&std::fs::read_to_string(dir.join("Cargo.toml")).ok()?).ok()?;
    let folder = match kind {
        "bench" => "benches",
        "test" => "tests",
        _ => "examples",
    };
    if let Some(targets) = own.get(kind).and_then(toml::Value::as_array) {
        for t in targets {
            if t.get("name").and_then(toml::Value::as_str) == Some(name) {
                let path = t
                    .get("path")
                    .and_then(toml::Value::as_str)
                    .map(|p| dir.join(p))
                    .unwrap_or_else(|| dir.join(folder).join(format!("{name}.rs")));
                return Some(path);
            }
        }
    }
    [
        dir.join(folder).join(format!("{name}.rs")),
        dir.join(folder).join(name).join("main.rs"),
    ]
    .into_iter()
    .find(|p| p.is_file())
}

/// Placeholders (`X`, `FILE`, `NAME`) and paths are taken as they are; a lower-case word must be
/// one of the possible values, when the help lists some.
fn is_literal_word(value: &str) -> bool {
    !value.is_empty() && value.chars().all(|c| c.is_ascii_lowercase() || c == '_')
}

fn check_value(
    option: &str,
    value: Option<&str>,
    values: &[String],
    at: &str,
) -> Result<(), String> {
    match value {
        Some(v) if !values.is_empty() && is_literal_word(v) && !values.iter().any(|p| p == v) => {
            Err(format!(
                "`{v}` is not a possible value of `{at} {option}` ({})",
                values.join(", ")
            ))
        }
        _ => Ok(()),
    }
}

/// Checks one invocation of a binary: `args` are its arguments. `Err` says what is wrong.
fn check_invocation(helps: &mut Helps, bin: &str, args: &[String]) -> Result<(), String> {
    let mut path: Vec<String> = Vec::new();
    let mut positional = 0usize;
    let mut i = 0;
    let shown = |path: &[String]| {
        std::iter::once(bin.to_string())
            .chain(path.iter().cloned())
            .collect::<Vec<_>>()
            .join(" ")
    };
    let help = |helps: &mut Helps, path: &[String]| -> Result<Rc<Help>, String> {
        helps
            .get(bin, path)
            .ok_or_else(|| format!("`{} --help` fails", shown(path)))
    };
    // The help of the current path; fetched again when the path grows.
    let mut h = help(helps, &path)?;
    while i < args.len() {
        let arg = &args[i];
        if let Some(long) = arg.strip_prefix("--").filter(|l| !l.is_empty()) {
            let name = format!("--{}", long.split('=').next().unwrap_or(long));
            match h.options.get(&name) {
                None => {
                    return Err(format!(
                        "`{name}` is not an option of `{}` (its --help lists {})",
                        shown(&path),
                        h.options
                            .keys()
                            .filter(|k| k.starts_with("--"))
                            .cloned()
                            .collect::<Vec<_>>()
                            .join(", ")
                    ))
                }
                Some((takes_value, values)) => {
                    let value = match long.split_once('=') {
                        Some((_, v)) => Some(v.to_string()),
                        None if *takes_value => {
                            i += 1;
                            args.get(i).cloned()
                        }
                        None => None,
                    };
                    check_value(&name, value.as_deref(), values, &shown(&path))?;
                }
            }
        } else if arg == "--" {
            // Everything after is positional.
        } else if arg.starts_with('-') && arg.len() > 1 {
            let short: String = arg.chars().take(2).collect();
            match h.options.get(&short) {
                None => return Err(format!("`{short}` is not an option of `{}`", shown(&path))),
                Some((takes_value, values)) => {
                    let value = if *takes_value && arg.len() == 2 {
                        i += 1;
                        args.get(i).cloned()
                    } else {
                        None
                    };
                    check_value(&short, value.as_deref(), values, &shown(&path))?;
                }
            }
        } else if positional == 0 && h.subcommands.contains(arg) {
            path.push(arg.clone());
            h = help(helps, &path)?;
        } else if positional == 0 && !h.subcommands.is_empty() && h.positionals.is_empty() {
            return Err(format!(
                "`{arg}` is not a subcommand of `{}` (its --help lists {})",
                shown(&path),
                h.subcommands.iter().cloned().collect::<Vec<_>>().join(", ")
            ));
        } else {
            // A positional argument: checked against its possible values when it has some
            // (the last positional takes every further word, as a `TOPIC...` does).
            let slot = h.positionals.get(positional).or(h.positionals.last());
            match slot {
                None => return Err(format!("`{}` takes no argument `{arg}`", shown(&path))),
                Some((name, values)) => {
                    if !values.is_empty() && !values.contains(arg) && is_literal_word(arg) {
                        return Err(format!(
                            "`{arg}` is not a possible value of `{}`'s {name} ({})",
                            shown(&path),
                            values.join(", ")
                        ));
                    }
                }
            }
            positional += 1;
        }
        i += 1;
    }
    Ok(())
}

/// What one simple command runs, if it is one of ours.
enum Invocation {
    Binary(String, Vec<String>),
    CargoTarget {
        package: String,
        kind: &'static str,
        name: String,
        args: Vec<String>,
    },
    None,
}

fn invocation(words: &[String]) -> Invocation {
    let mut words = words;
    // Environment assignments, then sudo and its options.
    while words.first().is_some_and(|w| {
        w.split_once('=').is_some_and(|(k, _)| {
            !k.is_empty()
                && k.chars()
                    .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
        })
    }) {
        words = &words[1..];
    }
    if words.first().is_some_and(|w| w == "sudo") {
        words = &words[1..];
        while let Some(w) = words.first() {
            if matches!(w.as_str(), "-u" | "-g" | "-C" | "-D" | "-h" | "-p" | "-U") {
                words = &words[2.min(words.len())..];
            } else if w.starts_with('-') {
                words = &words[1..];
            } else {
                break;
            }
        }
    }
    let Some(first) = words.first() else {
        return Invocation::None;
    };
    let name = Path::new(first)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("");
    if BINARIES.contains(&name) {
        return Invocation::Binary(name.to_string(), words[1..].to_vec());
    }
    if name != "cargo" || words.len() < 2 {
        return Invocation::None;
    }
    let sub = words[1].as_str();
    let (before, after) = match words.iter().position(|w| w == "--") {
        Some(p) => (&words[2..p], words[p + 1..].to_vec()),
        None => (&words[2..], Vec::new()),
    };
    let value = |flag: &str| {
        before
            .iter()
            .position(|w| w == flag)
            .and_then(|p| before.get(p + 1))
            .cloned()
    };
    let package = value("-p").or_else(|| value("--package"));
    match (sub, package) {
        ("run", Some(p)) if BINARIES.contains(&p.as_str()) && value("--example").is_none() => {
            Invocation::Binary(p, after)
        }
        ("run", Some(p)) if value("--example").is_some() => Invocation::CargoTarget {
            package: p,
            kind: "example",
            name: value("--example").expect("checked"),
            args: after,
        },
        ("bench", Some(p)) if value("--bench").is_some() => Invocation::CargoTarget {
            package: p,
            kind: "bench",
            name: value("--bench").expect("checked"),
            args: after,
        },
        ("test", Some(p)) if value("--test").is_some() => Invocation::CargoTarget {
            package: p,
            kind: "test",
            name: value("--test").expect("checked"),
            args: Vec::new(),
        },
        _ => Invocation::None,
    }
}

/// Checks a cargo target named on a command line; `Err` says what is wrong.
fn check_cargo_target(
    packages: &BTreeMap<String, PathBuf>,
    package: &str,
    kind: &str,
    name: &str,
    args: &[String],
) -> Result<(), String> {
    let dir = packages
        .get(package)
        .ok_or_else(|| format!("no package `{package}` in the workspace"))?;
    let source = target_source(dir, kind, name)
        .ok_or_else(|| format!("package `{package}` has no {kind} `{name}`"))?;
    if kind == "bench" {
        let text =
            std::fs::read_to_string(&source).map_err(|e| format!("{}: {e}", source.display()))?;
        for arg in args.iter().filter(|a| a.starts_with("--") && a.len() > 2) {
            if !text.contains(&format!("\"{arg}\"")) {
                return Err(format!(
                    "bench `{name}` of `{package}` reads no option `{arg}` ({} never names it)",
                    source.display()
                ));
            }
        }
    }
    Ok(())
}

/// Checks one command line against the binaries' `--help` or the workspace's cargo targets;
/// `None` when it runs none of them.
fn check_words(
    helps: &mut Helps,
    packages: &BTreeMap<String, PathBuf>,
    words: &[String],
) -> Option<Result<(), String>> {
    Some(match invocation(words) {
        Invocation::None => return None,
        Invocation::Binary(bin, args) => check_invocation(helps, &bin, &args),
        Invocation::CargoTarget {
            package,
            kind,
            name,
            args,
        } => check_cargo_target(packages, &package, kind, &name, &args),
    })
}

/// Every command line of a page's shell blocks checked; returns how many ran one of ours.
fn check_commands(
    page: &Page,
    helps: &mut Helps,
    packages: &BTreeMap<String, PathBuf>,
    failures: &mut Vec<String>,
) -> usize {
    let mut checked = 0;
    for block in &page.blocks {
        let lines = match block.lang.as_str() {
            "sh" | "bash" | "shell" | "console" => shell_lines(block),
            "ini" => block
                .text
                .lines()
                .enumerate()
                .filter_map(|(i, l)| {
                    let (key, value) = l.split_once('=')?;
                    key.starts_with("Exec").then(|| {
                        (
                            block.fence_line + 1 + i,
                            value.trim_start_matches(['-', '+', '!', '@']).to_string(),
                        )
                    })
                })
                .collect(),
            _ => continue,
        };
        for (line, text) in lines {
            for words in simple_commands(&text) {
                let Some(result) = check_words(helps, packages, &words) else {
                    continue;
                };
                checked += 1;
                eprintln!("{}:{line}: {}", page.path.display(), words.join(" "));
                if let Err(e) = result {
                    failures.push(format!(
                        "{}:{line}: `{}`: {e}",
                        page.path.display(),
                        words.join(" ")
                    ));
                }
            }
        }
    }
    // A command in running text (`umbrad replay run.mcap --max`), when it is one and not a
    // usage summary (brackets, alternatives, ellipses).
    for (line, span) in &page.spans {
        let runs_ours = BINARIES.iter().any(|b| span.starts_with(&format!("{b} ")))
            || span.starts_with("cargo ");
        if !runs_ours || span.contains(['[', '|', '<']) || span.contains("...") {
            continue;
        }
        for words in simple_commands(span) {
            let Some(result) = check_words(helps, packages, &words) else {
                continue;
            };
            checked += 1;
            eprintln!(
                "{}:{line}: {} (in the text)",
                page.path.display(),
                words.join(" ")
            );
            if let Err(e) = result {
                failures.push(format!("{}:{line}: `{span}`: {e}", page.path.display()));
            }
        }
    }
    checked
}

// ---------------------------------------------------------------------------------------------
// Links

fn check_links(
    page: &Page,
    anchors: &BTreeMap<PathBuf, BTreeSet<String>>,
    failures: &mut Vec<String>,
) {
    let dir = page.path.parent().unwrap_or(Path::new(""));
    for (line, dest) in &page.links {
        if dest.contains("://") || dest.starts_with("mailto:") {
            continue;
        }
        let (file, anchor) = match dest.split_once('#') {
            Some((f, a)) => (f, Some(a)),
            None => (dest.as_str(), None),
        };
        let target = if file.is_empty() {
            page.path.clone()
        } else {
            normalize(&dir.join(file))
        };
        let at = format!("{}:{line}: link `{dest}`", page.path.display());
        if !root().join(&target).exists() {
            failures.push(format!("{at}: {} does not exist", target.display()));
            continue;
        }
        if let Some(anchor) = anchor {
            let known = anchors.get(&target).cloned().unwrap_or_else(|| {
                if target.extension().is_some_and(|e| e == "md") {
                    read_page(&target).anchors
                } else {
                    BTreeSet::new()
                }
            });
            if !known.contains(anchor) {
                failures.push(format!(
                    "{at}: {} has no heading with the anchor `#{anchor}`",
                    target.display()
                ));
            }
        }
    }
}

/// `docs/../config/x` -> `config/x`.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------

#[test]
fn the_pages_agree_with_the_code() {
    let pages: Vec<Page> = pages().iter().map(|p| read_page(p)).collect();
    assert!(pages.len() > 10, "README.md and the pages of docs/");
    let anchors: BTreeMap<PathBuf, BTreeSet<String>> = pages
        .iter()
        .map(|p| (p.path.clone(), p.anchors.clone()))
        .collect();
    let packages = packages();
    let mut helps = Helps::default();
    let mut failures = Vec::new();
    let (mut tomls, mut skipped, mut commands) = (0, 0, 0);
    for page in &pages {
        for block in page.blocks.iter().filter(|b| b.lang == "toml") {
            if matches!(toml_kind(block.marker.as_deref()), Ok(TomlKind::Skip)) {
                skipped += 1;
            } else {
                tomls += 1;
            }
            if let Err(e) = check_toml(&page.path, block) {
                failures.push(e);
            }
        }
        // A marker that stands before no TOML block is a mistake.
        for (line, marker) in &page.markers {
            let before_toml = page
                .blocks
                .iter()
                .any(|b| b.lang == "toml" && b.fence_line == line + 1);
            if !before_toml {
                failures.push(format!(
                    "{}:{line}: the marker `{marker}` must be on the line before a ```toml fence",
                    page.path.display()
                ));
            }
        }
        commands += check_commands(page, &mut helps, &packages, &mut failures);
        check_links(page, &anchors, &mut failures);
    }
    eprintln!(
        "docs: {} pages, {tomls} TOML blocks parsed ({skipped} skipped), {commands} command lines checked",
        pages.len()
    );
    assert!(tomls >= 3, "the pages have TOML blocks: {tomls} found");
    assert!(
        commands >= 25,
        "the pages have command lines: {commands} found"
    );
    assert!(
        failures.is_empty(),
        "the documentation disagrees with the code:\n{}",
        failures.join("\n")
    );
}

/// The checks above must catch what they are for: a misspelled key in a configuration block
/// (whole or laid over a base), a misspelled rig key, an unknown option, an unknown subcommand,
/// a bench that does not exist.
#[test]
fn the_checks_catch_mistakes() {
    let dir = std::env::temp_dir().join(format!("umbra-docs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    let page = |text: &str| -> Page {
        let path = dir.join("page.md");
        std::fs::write(&path, text).expect("the scratch page");
        // read_page reads relative to the repository; an absolute path joins as itself.
        read_page(&path)
    };
    let check = |text: &str| -> Vec<String> {
        let p = page(text);
        p.blocks
            .iter()
            .filter(|b| b.lang == "toml")
            .filter_map(|b| check_toml(&p.path, b).err())
            .collect()
    };

    let gps = "[gps]\nreplay = \"replay/ublox-neo-m9n-nmea.log\"\nbaud = 9600\n";
    let good = format!("# t\n\n```toml\n{gps}```\n");
    assert_eq!(check(&good), Vec::<String>::new());
    let bad = check(&format!(
        "# t\n\ntext\n\n```toml\n{gps}reconect_min_s = 1.0\n```\n"
    ));
    assert_eq!(bad.len(), 1, "{bad:?}");
    assert!(
        bad[0].contains("page.md:9:") && bad[0].contains("reconect_min_s"),
        "the misspelled key, at its line: {bad:?}"
    );
    let bad = check(&format!("```toml\n{}```\n", gps.replace("9600", "0")));
    assert!(
        bad.len() == 1 && bad[0].contains("baud"),
        "an invalid value: {bad:?}"
    );

    let observer = "<!-- docs-test: config over camera = [{ id = 0, name = \"front\", rig = \"rigs/example-5beam.toml\", source = \"bus\" }] -->\n```toml\n[[camera]]\nid = 3\nname = \"side\"\nrig = \"rigs/example-observer.toml\"\nsource = \"bus\"\nobserves = 0\n";
    assert_eq!(check(&format!("{observer}```\n")), Vec::<String>::new());
    let bad = check(&format!("{observer}observe_windw_ms = 50.0\n```\n"));
    assert!(
        bad.len() == 1 && bad[0].contains("page.md:9:") && bad[0].contains("observe_windw_ms"),
        "a misspelled key laid over a base: {bad:?}"
    );

    let rig = "<!-- docs-test: rig over config/rigs/example-5beam.toml -->\n```toml\n[camera]\nwidth = 1280\nheight = 720\nfx = 1400.0\nfy = 1400.0\ncx = 646.3\ncy = 355.8\n";
    assert_eq!(check(&format!("{rig}```\n")), Vec::<String>::new());
    let bad = check(&format!(
        "{rig}distorsion = [0.0, 0.0, 0.0, 0.0, 0.0]\n```\n"
    ));
    assert!(
        bad.len() == 1 && bad[0].contains("distorsion"),
        "a misspelled rig key: {bad:?}"
    );
    let bad = check("<!-- docs-test: skip: x -->\n```toml\na = 1\n```\n");
    assert!(
        bad.len() == 1 && bad[0].contains("must say what it is"),
        "{bad:?}"
    );

    let packages = packages();
    let mut helps = Helps::default();
    let commands = |text: &str, helps: &mut Helps| -> (usize, Vec<String>) {
        let mut failures = Vec::new();
        let n = check_commands(&page(text), helps, &packages, &mut failures);
        (n, failures)
    };
    let (n, failures) = commands(
        "```sh\numbrad --config x.toml --record run.mcap   # a comment --not-an-option\n\
         cargo run --release -p umbractl -- --config c.toml watch gps position --format json | head\n\
         sudo -u umbra umbractl route show\n\
         umbra-sim run S.toml [--speed X | --max] [--seed N]\n          [--plot FILE.svg]\n\
         cargo bench -p umbra-tests --bench latency -- --subscribers 64 --no-gpsd\n\
         cargo test -p umbrad --test nav_harness -- --nocapture\n```\n",
        &mut helps,
    );
    assert_eq!((n, failures), (6, Vec::<String>::new()));
    for (line, wrong) in [
        (
            "umbrad replay run.mcap --dmup",
            "`--dmup` is not an option of `umbrad replay`",
        ),
        (
            "target/release/umbra-sim walk S.toml",
            "`walk` is not a subcommand of `umbra-sim`",
        ),
        (
            "umbractl --config c.toml watch gsp",
            "`gsp` is not a possible value",
        ),
        (
            "umbractl route load --speed 2 f.gpx",
            "`--speed` is not an option of `umbractl route load`",
        ),
        (
            "cargo bench -p umbrad --bench laser_acuracy",
            "package `umbrad` has no bench `laser_acuracy`",
        ),
        (
            "cargo bench -p umbra-tests --bench latency -- --subscriber 3",
            "reads no option `--subscriber`",
        ),
        (
            "cargo test -p umbra-tests --test doc",
            "package `umbra-tests` has no test `doc`",
        ),
        (
            "sudo -u umbra umbractl status --format jsn",
            "`jsn` is not a possible value",
        ),
        (
            "ExecStart=/usr/bin/umbrad --config /etc/umbra/umbrad.toml --recrd /var/lib/umbra/",
            "`--recrd` is not an option of `umbrad`",
        ),
    ] {
        let lang = if line.starts_with("Exec") {
            "ini"
        } else {
            "sh"
        };
        let (_, failures) = commands(&format!("# t\n\n```{lang}\n{line}\n```\n"), &mut helps);
        assert!(
            failures.len() == 1
                && failures[0].contains("page.md:4:")
                && failures[0].contains(wrong),
            "{line}: {failures:?}"
        );
    }

    let p = page("# A heading\n\n[ok](#a-heading) [bad](#a-headin) [gone](nowhere.md)\n");
    let mut failures = Vec::new();
    check_links(
        &p,
        &BTreeMap::from([(p.path.clone(), p.anchors.clone())]),
        &mut failures,
    );
    assert_eq!(failures.len(), 2, "{failures:?}");
    std::fs::remove_dir_all(&dir).expect("the scratch directory removed");
}

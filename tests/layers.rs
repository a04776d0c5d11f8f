//! The layer check: no module of the library names a module of a higher layer.
//!
//! The layer order is written here once, in [`LAYERS`]; src/lib.rs, README.md and
//! docs/design/ARCHITECTURE.md point to this table. The rules:
//!
//! * a module may use itself and the modules of lower layers, nothing else: the two modules of
//!   the bottom layer, `geom` and `solve`, may not use each other;
//! * test code (an item or module under `#[cfg(test)]`, judged by the attribute on the item or
//!   on the `mod` declaration in the parent file, never by a file's name) may also use
//!   [`TEST_FIXTURE_READER`] (`import`), to read its fixtures from tests/data;
//! * [`TEST_SUPPORT`] modules (`src/testing.rs`) are test code that any test code may use; each
//!   is checked as test code of the layer module it names;
//! * the binary (`main.rs`, [`BINARY`]) sits on top and reaches the library through
//!   [`LIB_CRATE`].
//!
//! The check parses what it checks (syn): it follows the `mod` declarations from src/lib.rs and
//! src/main.rs (with `#[path]` attributes and inline `mod x { … }` blocks), so every file has its
//! module path and its test status, and it collects every path that names a module of the
//! library: `use` trees (groups, nested groups, renames, globs, over any number of lines), paths
//! in expressions, types, patterns and attributes (also the string paths of attributes such as
//! `#[serde(with = "…")]`), the token trees of macro calls, and `self::` and `super::` paths
//! resolved against the module they are written in. Each is counted by the top-level module it
//! lands in. A `.rs` file under src/ that no `mod` declaration reaches is an error too: its
//! layer would be unknown.
//!
//! [`check_tree`] takes the source folder, so the same code checks src/ and the scratch trees
//! of the tests of the check itself below.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use proc_macro2::{Delimiter, Span, TokenStream, TokenTree};
use syn::punctuated::Punctuated;
use syn::visit::Visit;
use syn::{Attribute, Expr, Item, Lit, Meta, Token, UseTree};

/// The layer order, lowest first: layer n is `LAYERS[n - 1]`. The one place it is written.
///
/// A module may use itself and the modules of lower layers. Layer 1 holds two modules that may
/// not use each other: `geom` is pure geometry and stays solver-free, `solve` knows nothing of
/// geometry or rods.
const LAYERS: &[&[&str]] = &[
    &["geom", "solve"],
    &["rod"],
    &["linkage"],
    &["design"],
    &["import"],
    &["stages"],
    &["export"],
    &["job"],
];

/// The binary, one layer above the last of [`LAYERS`].
const BINARY: &str = "main.rs";

/// The library's crate name, through which the binary uses it.
const LIB_CRATE: &str = "cshell_batch";

/// The one module test code may use beyond its own and lower layers: the readers of the
/// fixtures in tests/data.
const TEST_FIXTURE_READER: &str = "import";

/// Test-support modules, compiled only for tests: any test code may use them, and each is
/// checked as test code of the layer module named beside it (`testing` holds seeded generators
/// and fixtures built from `geom`, `rod` and `import`).
const TEST_SUPPORT: &[(&str, &str)] = &[("testing", "rod")];

/// The layer number of a module of [`LAYERS`].
fn layer_of(module: &str) -> Option<usize> {
    LAYERS
        .iter()
        .position(|layer| layer.contains(&module))
        .map(|i| i + 1)
}

/// The layer number of the binary.
fn binary_layer() -> usize {
    LAYERS.len() + 1
}

/// The layer module a test-support module is checked as.
fn test_support_layer(module: &str) -> Option<&'static str> {
    TEST_SUPPORT
        .iter()
        .find(|(name, _)| *name == module)
        .map(|(_, layer)| *layer)
}

/// The crate a file belongs to.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Crate {
    Lib,
    Bin,
}

/// A path that names a module of the library.
#[derive(Debug)]
struct Reference {
    line: usize,
    /// The path as written (segments joined by `::`).
    written: String,
    /// The library path it resolves to, without `crate`: `["job", "X"]`; empty is the crate root.
    target: Vec<String>,
    /// A glob import (`…::*`) of `target`.
    glob: bool,
    /// Written in test code.
    test: bool,
}

/// A `mod name;` declaration (no body), to be followed into its file.
struct ModDecl {
    name: String,
    line: usize,
    path_attr: Option<String>,
    /// The inline modules between the file's top and the declaration.
    inline: Vec<String>,
    /// The declared module's path.
    module: Vec<String>,
    test: bool,
}

/// What the check saw, and what it found wrong.
#[derive(Debug, Default)]
struct Checked {
    /// One line per violation or unplaceable file, `src/path.rs:LINE: …`.
    problems: Vec<String>,
    /// The files parsed.
    files: usize,
    /// The references to the library's modules collected.
    references: usize,
}

/// Checks the source tree in `root` (the folder holding lib.rs and main.rs).
fn check_tree(root: &Path) -> Checked {
    let mut checked = Checked::default();
    let mut reached = BTreeSet::new();
    let mut top_level = BTreeSet::new();
    for (file, krate) in [("lib.rs", Crate::Lib), ("main.rs", Crate::Bin)] {
        let path = root.join(file);
        if path.is_file() {
            let unit = Unit {
                root,
                path,
                krate,
                module: Vec::new(),
                test: false,
                mod_rs: true,
            };
            check_file(&unit, &mut checked, &mut reached, &mut top_level);
        }
    }
    if root.join("lib.rs").is_file() {
        for module in LAYERS.iter().flat_map(|layer| layer.iter()) {
            if !top_level.contains(*module) {
                checked.problems.push(format!(
                    "{}: declares no module `{module}`, which LAYERS in tests/layers.rs names",
                    display(root, &root.join("lib.rs"))
                ));
            }
        }
    }
    let mut all = Vec::new();
    rust_files(root, &mut all);
    for file in all {
        if !reached.contains(&file) {
            checked.problems.push(format!(
                "{}: no `mod` declaration from lib.rs or main.rs reaches this file, so its layer \
                 is unknown",
                display(root, &file)
            ));
        }
    }
    checked
}

/// One source file to check: where it is and which module it is.
struct Unit<'a> {
    root: &'a Path,
    path: PathBuf,
    krate: Crate,
    module: Vec<String>,
    test: bool,
    /// lib.rs, main.rs, a mod.rs or a file named by `#[path]`: its child modules' files are
    /// found beside it rather than in a folder named after it.
    mod_rs: bool,
}

fn check_file(
    unit: &Unit,
    checked: &mut Checked,
    reached: &mut BTreeSet<PathBuf>,
    top_level: &mut BTreeSet<String>,
) {
    let shown = display(unit.root, &unit.path);
    if !reached.insert(unit.path.clone()) {
        checked
            .problems
            .push(format!("{shown}: reached by two `mod` declarations"));
        return;
    }
    let source = match fs::read_to_string(&unit.path) {
        Ok(source) => source,
        Err(e) => {
            checked.problems.push(format!("{shown}: unreadable: {e}"));
            return;
        }
    };
    let file = match syn::parse_file(&source) {
        Ok(file) => file,
        Err(e) => {
            let line = e.span().start().line;
            checked
                .problems
                .push(format!("{shown}:{line}: does not parse: {e}"));
            return;
        }
    };
    checked.files += 1;
    let mut collector = Collector {
        krate: unit.krate,
        module: unit.module.clone(),
        test: unit.test || is_cfg_test(&file.attrs),
        inline: Vec::new(),
        references: Vec::new(),
        declarations: Vec::new(),
    };
    collector.visit_file(&file);
    checked.references += collector.references.len();

    // The module the file belongs to, the layer module it is checked as, and its layer.
    let from = match (unit.krate, unit.module.first()) {
        (Crate::Bin, _) => Some((BINARY, BINARY, binary_layer())),
        // The crate root declares the layers; what it names is not checked.
        (Crate::Lib, None) => None,
        (Crate::Lib, Some(top)) => {
            let checked_as = test_support_layer(top).unwrap_or(top);
            match layer_of(checked_as) {
                Some(layer) => Some((top.as_str(), checked_as, layer)),
                None => {
                    checked.problems.push(format!(
                        "{shown}: module `{top}` is in no layer of LAYERS in tests/layers.rs"
                    ));
                    None
                }
            }
        }
    };
    if let Some((from, checked_as, from_layer)) = from {
        for reference in &collector.references {
            if let Some(problem) = judge(from, checked_as, from_layer, reference) {
                checked
                    .problems
                    .push(format!("{shown}:{}: {problem}", reference.line));
            }
        }
    }

    let parent = unit
        .path
        .parent()
        .expect("a file has a folder")
        .to_path_buf();
    let own_dir = if unit.mod_rs {
        parent.clone()
    } else {
        parent.join(unit.path.file_stem().expect("a .rs file has a stem"))
    };
    for decl in collector.declarations {
        if unit.krate == Crate::Lib && unit.module.is_empty() && decl.inline.is_empty() {
            top_level.insert(decl.name.clone());
        }
        let inline_dir = decl
            .inline
            .iter()
            .fold(own_dir.clone(), |dir, name| dir.join(name));
        let child = match &decl.path_attr {
            Some(path) if decl.inline.is_empty() => parent.join(path),
            Some(path) => inline_dir.join(path),
            None => {
                let flat = inline_dir.join(format!("{}.rs", decl.name));
                let nested = inline_dir.join(&decl.name).join("mod.rs");
                match (flat.is_file(), nested.is_file()) {
                    (true, false) => flat,
                    (false, true) => nested,
                    (both, _) => {
                        checked.problems.push(format!(
                            "{shown}:{}: `mod {}` has {} file ({} or {})",
                            decl.line,
                            decl.name,
                            if both { "more than one" } else { "no" },
                            display(unit.root, &flat),
                            display(unit.root, &nested)
                        ));
                        continue;
                    }
                }
            }
        };
        let child_unit = Unit {
            root: unit.root,
            mod_rs: decl.path_attr.is_some()
                || child.file_name().is_some_and(|name| name == "mod.rs"),
            path: child,
            krate: unit.krate,
            module: decl.module,
            test: decl.test,
        };
        check_file(&child_unit, checked, reached, top_level);
    }
}

/// The problem with `reference`, written in module `from` (checked as the layer module
/// `checked_as`, of layer `from_layer`), if any.
fn judge(from: &str, checked_as: &str, from_layer: usize, reference: &Reference) -> Option<String> {
    let shown = format!(
        "crate::{}{}",
        reference.target.join("::"),
        if reference.glob { "::*" } else { "" }
    );
    let written = if reference.written == shown {
        String::new()
    } else {
        format!(" (written `{}`)", reference.written)
    };
    let in_test = if reference.test {
        " in test code, which may use its own and lower layers and `import` only"
    } else {
        ""
    };
    let Some(to) = reference.target.first() else {
        return reference.glob.then(|| {
            format!(
                "`{from}` (layer {from_layer}) uses `crate::*`{written}, a glob of the crate \
                 root that names every layer"
            )
        });
    };
    if to == from || to == checked_as {
        return None;
    }
    if test_support_layer(to).is_some() {
        let from_test_code = reference.test || test_support_layer(from).is_some();
        return (!from_test_code).then(|| {
            format!(
                "`{from}` (layer {from_layer}) uses `{shown}`{written}, test support, outside \
                 test code"
            )
        });
    }
    let Some(to_layer) = layer_of(to) else {
        return Some(format!(
            "`{from}` (layer {from_layer}) uses `{shown}`{written}, which is in no layer of \
             LAYERS in tests/layers.rs"
        ));
    };
    let allowed = to_layer < from_layer || (reference.test && to == TEST_FIXTURE_READER);
    (!allowed).then(|| {
        format!("`{from}` (layer {from_layer}) uses `{shown}` (layer {to_layer}){written}{in_test}")
    })
}

/// Resolves the segments of a path written in module `current` of crate `krate` to a path of
/// the library (without `crate`), or `None` when it names nothing of the library (std, another
/// crate, a local name, or the binary's own modules).
fn resolve(krate: Crate, current: &[String], segments: &[String]) -> Option<Vec<String>> {
    let first = segments.first()?.as_str();
    let (mut base, mut rest) = match first {
        LIB_CRATE => (Vec::new(), &segments[1..]),
        "crate" if krate == Crate::Lib => (Vec::new(), &segments[1..]),
        "self" | "super" if krate == Crate::Lib => (current.to_vec(), segments),
        _ => return None,
    };
    while let Some(segment) = rest.first() {
        match segment.as_str() {
            "self" => {}
            // Above the crate root: not a path that compiles.
            "super" => {
                base.pop()?;
            }
            _ => break,
        }
        rest = &rest[1..];
    }
    base.extend(rest.iter().cloned());
    Some(base)
}

/// Walks one file's syntax tree and collects its references and `mod` declarations.
struct Collector {
    krate: Crate,
    /// The module being walked (the file's, extended by inline modules).
    module: Vec<String>,
    test: bool,
    inline: Vec<String>,
    references: Vec<Reference>,
    declarations: Vec<ModDecl>,
}

impl Collector {
    fn record(&mut self, span: Span, segments: Vec<String>, glob: bool) {
        let Some(target) = resolve(self.krate, &self.module, &segments) else {
            return;
        };
        // `pub(crate)`, `pub(super)`, `self` as a value: no module of a layer.
        if target.is_empty() && !glob {
            return;
        }
        let mut written = segments.join("::");
        if glob {
            written.push_str("::*");
        }
        self.references.push(Reference {
            line: span.start().line,
            written,
            target,
            glob,
            test: self.test,
        });
    }

    fn use_tree(&mut self, tree: &UseTree, prefix: &mut Vec<String>) {
        match tree {
            UseTree::Path(path) => {
                prefix.push(path.ident.to_string());
                self.use_tree(&path.tree, prefix);
                prefix.pop();
            }
            UseTree::Name(name) => self.use_leaf(&name.ident, prefix),
            UseTree::Rename(rename) => self.use_leaf(&rename.ident, prefix),
            UseTree::Glob(glob) => self.record(glob.star_token.spans[0], prefix.clone(), true),
            UseTree::Group(group) => {
                for item in &group.items {
                    self.use_tree(item, prefix);
                }
            }
        }
    }

    fn use_leaf(&mut self, ident: &syn::Ident, prefix: &[String]) {
        let mut segments = prefix.to_vec();
        // `use a::b::{self}` names `a::b`.
        if ident != "self" || segments.is_empty() {
            segments.push(ident.to_string());
        }
        self.record(ident.span(), segments, false);
    }

    /// Paths in the token trees of a macro call or an attribute: `crate::…`, `super::…`,
    /// `self::…` and `cshell_batch::…` chains, and `prefix::{…}` use groups. With `strings`,
    /// string literals that parse as such a path too (attributes such as `#[serde(with = "…")]`).
    fn tokens(&mut self, tokens: TokenStream, strings: bool) {
        let trees: Vec<TokenTree> = tokens.into_iter().collect();
        let colons = |i: usize| {
            matches!(trees.get(i), Some(TokenTree::Punct(p)) if p.as_char() == ':')
                && matches!(trees.get(i + 1), Some(TokenTree::Punct(p)) if p.as_char() == ':')
        };
        let mut i = 0;
        while i < trees.len() {
            match &trees[i] {
                TokenTree::Group(group) => self.tokens(group.stream(), strings),
                TokenTree::Literal(literal) if strings => {
                    let tree = TokenTree::Literal(literal.clone());
                    if let Ok(Lit::Str(text)) = syn::parse2::<Lit>(tree.into()) {
                        if let Ok(path) = text.parse::<syn::Path>() {
                            self.visit_path(&path);
                        }
                    }
                }
                TokenTree::Ident(ident) => {
                    let name = ident.to_string();
                    let starts = matches!(name.as_str(), "crate" | "super" | "self" | LIB_CRATE);
                    let middle = i >= 2 && colons(i - 2);
                    if starts && !middle && colons(i + 1) {
                        let mut segments = vec![name];
                        let mut j = i + 1;
                        while colons(j) {
                            match trees.get(j + 2) {
                                Some(TokenTree::Ident(next)) => {
                                    segments.push(next.to_string());
                                    j += 3;
                                }
                                Some(TokenTree::Group(group))
                                    if group.delimiter() == Delimiter::Brace =>
                                {
                                    let written: TokenStream =
                                        trees[i..j + 3].iter().cloned().collect();
                                    if let Ok(tree) = syn::parse2::<UseTree>(written) {
                                        self.use_tree(&tree, &mut Vec::new());
                                    }
                                    segments.clear();
                                    j += 3;
                                    break;
                                }
                                _ => break,
                            }
                        }
                        if segments.len() > 1 {
                            self.record(ident.span(), segments, false);
                        }
                        i = j;
                        continue;
                    }
                }
                _ => {}
            }
            i += 1;
        }
    }

    /// Walks `visit` with the test flag set when `attrs` put it under `#[cfg(test)]`.
    fn scoped(&mut self, attrs: &[Attribute], visit: impl FnOnce(&mut Self)) {
        let outer = self.test;
        self.test |= is_cfg_test(attrs);
        visit(self);
        self.test = outer;
    }
}

impl<'ast> Visit<'ast> for Collector {
    fn visit_item(&mut self, item: &'ast Item) {
        self.scoped(item_attrs(item), |c| syn::visit::visit_item(c, item));
    }

    fn visit_impl_item(&mut self, item: &'ast syn::ImplItem) {
        let attrs: &[Attribute] = match item {
            syn::ImplItem::Const(i) => &i.attrs,
            syn::ImplItem::Fn(i) => &i.attrs,
            syn::ImplItem::Type(i) => &i.attrs,
            syn::ImplItem::Macro(i) => &i.attrs,
            _ => &[],
        };
        self.scoped(attrs, |c| syn::visit::visit_impl_item(c, item));
    }

    fn visit_trait_item(&mut self, item: &'ast syn::TraitItem) {
        let attrs: &[Attribute] = match item {
            syn::TraitItem::Const(i) => &i.attrs,
            syn::TraitItem::Fn(i) => &i.attrs,
            syn::TraitItem::Type(i) => &i.attrs,
            syn::TraitItem::Macro(i) => &i.attrs,
            _ => &[],
        };
        self.scoped(attrs, |c| syn::visit::visit_trait_item(c, item));
    }

    fn visit_local(&mut self, local: &'ast syn::Local) {
        self.scoped(&local.attrs, |c| syn::visit::visit_local(c, local));
    }

    fn visit_item_mod(&mut self, item: &'ast syn::ItemMod) {
        for attr in &item.attrs {
            self.visit_attribute(attr);
        }
        let name = item.ident.to_string();
        match &item.content {
            Some((_, items)) => {
                self.module.push(name.clone());
                self.inline.push(name);
                for item in items {
                    self.visit_item(item);
                }
                self.module.pop();
                self.inline.pop();
            }
            None => {
                let mut module = self.module.clone();
                module.push(name.clone());
                self.declarations.push(ModDecl {
                    name,
                    line: item.ident.span().start().line,
                    path_attr: path_attr(&item.attrs),
                    inline: self.inline.clone(),
                    module,
                    test: self.test,
                });
            }
        }
    }

    fn visit_item_use(&mut self, item: &'ast syn::ItemUse) {
        for attr in &item.attrs {
            self.visit_attribute(attr);
        }
        self.use_tree(&item.tree, &mut Vec::new());
    }

    fn visit_path(&mut self, path: &'ast syn::Path) {
        if let Some(first) = path.segments.first() {
            let segments = path.segments.iter().map(|s| s.ident.to_string()).collect();
            self.record(first.ident.span(), segments, false);
        }
        syn::visit::visit_path(self, path);
    }

    fn visit_macro(&mut self, mac: &'ast syn::Macro) {
        self.tokens(mac.tokens.clone(), false);
        syn::visit::visit_macro(self, mac);
    }

    fn visit_attribute(&mut self, attr: &'ast Attribute) {
        if attr.path().is_ident("doc") || attr.path().is_ident("path") {
            return;
        }
        match &attr.meta {
            Meta::List(list) => self.tokens(list.tokens.clone(), true),
            Meta::NameValue(pair) => {
                if let Expr::Lit(syn::ExprLit {
                    lit: Lit::Str(text),
                    ..
                }) = &pair.value
                {
                    if let Ok(path) = text.parse::<syn::Path>() {
                        self.visit_path(&path);
                    }
                }
            }
            Meta::Path(_) => {}
        }
        syn::visit::visit_attribute(self, attr);
    }
}

fn item_attrs(item: &Item) -> &[Attribute] {
    match item {
        Item::Const(i) => &i.attrs,
        Item::Enum(i) => &i.attrs,
        Item::ExternCrate(i) => &i.attrs,
        Item::Fn(i) => &i.attrs,
        Item::ForeignMod(i) => &i.attrs,
        Item::Impl(i) => &i.attrs,
        Item::Macro(i) => &i.attrs,
        Item::Mod(i) => &i.attrs,
        Item::Static(i) => &i.attrs,
        Item::Struct(i) => &i.attrs,
        Item::Trait(i) => &i.attrs,
        Item::TraitAlias(i) => &i.attrs,
        Item::Type(i) => &i.attrs,
        Item::Union(i) => &i.attrs,
        Item::Use(i) => &i.attrs,
        _ => &[],
    }
}

/// Whether `attrs` hold a `#[cfg(…)]` whose predicate holds only in test builds.
fn is_cfg_test(attrs: &[Attribute]) -> bool {
    attrs.iter().any(|attr| {
        attr.path().is_ident("cfg")
            && attr
                .parse_args::<Meta>()
                .is_ok_and(|predicate| implies_test(&predicate))
    })
}

fn implies_test(predicate: &Meta) -> bool {
    let nested = |list: &syn::MetaList| -> Vec<Meta> {
        list.parse_args_with(Punctuated::<Meta, Token![,]>::parse_terminated)
            .map(|items| items.into_iter().collect())
            .unwrap_or_default()
    };
    match predicate {
        Meta::Path(path) => path.is_ident("test"),
        Meta::List(list) if list.path.is_ident("all") => nested(list).iter().any(implies_test),
        Meta::List(list) if list.path.is_ident("any") => {
            let items = nested(list);
            !items.is_empty() && items.iter().all(implies_test)
        }
        _ => false,
    }
}

fn path_attr(attrs: &[Attribute]) -> Option<String> {
    attrs.iter().find_map(|attr| match &attr.meta {
        Meta::NameValue(pair) if pair.path.is_ident("path") => match &pair.value {
            Expr::Lit(syn::ExprLit {
                lit: Lit::Str(text),
                ..
            }) => Some(text.value()),
            _ => None,
        },
        _ => None,
    })
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|ext| ext == "rs") {
            out.push(path);
        }
    }
}

/// `src/geom/mesh.rs`: the path from the root folder's own name on.
fn display(root: &Path, path: &Path) -> String {
    let name = root
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let relative = path.strip_prefix(root).unwrap_or(path);
    format!("{name}/{}", relative.to_string_lossy().replace('\\', "/"))
}

/// The crate's own source tree keeps the layer order.
#[test]
fn src_follows_the_layer_order() {
    let checked = check_tree(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(
        checked.problems.is_empty(),
        "{} layer problem(s) (the order is LAYERS in tests/layers.rs):\n{}",
        checked.problems.len(),
        checked.problems.join("\n")
    );
    // Not a vacuous pass: the walk saw the whole tree and its paths.
    assert!(checked.files > 150, "{} files parsed", checked.files);
    assert!(
        checked.references > 1000,
        "{} references",
        checked.references
    );
}

#[test]
fn paths_resolve_against_the_module_they_are_written_in() {
    let module = |m: &str| -> Vec<String> { m.split("::").map(String::from).collect() };
    let resolved = |krate, current: &str, path: &str| {
        resolve(krate, &module(current), &module(path)).map(|p| p.join("::"))
    };
    let lib = Crate::Lib;
    // src/geom/a/b.rs is crate::geom::a::b.
    assert_eq!(
        resolved(lib, "geom::a::b", "super::super::x").as_deref(),
        Some("geom::x")
    );
    assert_eq!(
        resolved(lib, "geom::a", "super::super::job::X").as_deref(),
        Some("job::X")
    );
    assert_eq!(
        resolved(lib, "geom::a", "self::inner::f").as_deref(),
        Some("geom::a::inner::f")
    );
    assert_eq!(
        resolved(lib, "geom", "crate::solve::F").as_deref(),
        Some("solve::F")
    );
    assert_eq!(resolved(lib, "geom", "super::super::x"), None);
    assert_eq!(resolved(lib, "geom", "std::fmt::Debug"), None);
    assert_eq!(
        resolved(Crate::Bin, "", "cshell_batch::job::run").as_deref(),
        Some("job::run")
    );
    assert_eq!(resolved(Crate::Bin, "", "crate::cli::Args"), None);
}

/// A source tree in a tempdir, as `<tempdir>/src/…`.
struct Scratch {
    _dir: tempfile::TempDir,
    src: PathBuf,
}

/// A tree that keeps the layer order, with a test module, a `super::super` path that stays
/// inside its module, `self::` paths, downward groups and the binary.
const CLEAN_TREE: Files = &[
    (
        "lib.rs",
        "pub mod geom;\npub mod solve;\npub mod rod;\npub mod linkage;\npub mod design;\n\
         pub mod import;\npub mod stages;\npub mod export;\npub mod job;\n\
         #[cfg(test)]\nmod testing;\n",
    ),
    ("main.rs", "use cshell_batch::job::X;\n\nfn main() {\n    cshell_batch::export::show();\n}\n"),
    ("geom/mod.rs", "pub mod a;\npub mod shared;\n\npub struct A;\n"),
    ("geom/a/mod.rs", "pub mod b;\n"),
    ("geom/a/b.rs", "use super::super::shared::Point;\n\npub struct Local(pub Point);\n"),
    ("geom/shared.rs", "pub struct Point;\n"),
    ("solve.rs", "pub struct Newton;\n"),
    (
        "rod.rs",
        "use crate::geom::A;\nuse crate::solve::Newton;\n\npub struct Rod(pub A, pub Newton);\n",
    ),
    (
        "linkage/mod.rs",
        "pub mod joint;\n\nuse crate::{geom::A, rod::Rod};\n\npub struct Linkage(pub A, pub Rod);\n\n\
         #[cfg(test)]\nmod tests;\n",
    ),
    (
        "linkage/joint.rs",
        "use super::super::rod::Rod;\nuse super::Linkage;\n\npub fn joint(_: &Linkage, _: &Rod) {}\n",
    ),
    ("linkage/tests.rs", "use super::Linkage;\nuse crate::testing::Lcg;\n"),
    (
        "design.rs",
        "use crate::linkage::{joint::joint, Linkage};\n\npub fn design(l: &Linkage) {\n    \
         joint(l, &crate::rod::Rod(crate::geom::A, crate::solve::Newton));\n}\n",
    ),
    ("import.rs", "use crate::design::design;\n\npub fn read() {}\n"),
    (
        "stages/mod.rs",
        "pub mod deploy;\n\npub use self::deploy::run;\n\npub fn a() {}\npub fn b() {}\npub struct S;\n",
    ),
    (
        "stages/deploy.rs",
        "use crate::import::read;\nuse self::inner::Step;\n\nmod inner {\n    pub struct Step;\n}\n\n\
         pub fn run() {\n    read();\n}\n",
    ),
    (
        "export.rs",
        "use crate::stages::{deploy, S};\n\npub struct Table;\n\npub fn show() {\n    \
         println!(\"{:?}\", crate::stages::a());\n}\n",
    ),
    (
        "job/mod.rs",
        "use crate::{export::Table, stages::S};\n\npub struct X;\npub struct B;\npub fn f() {}\n",
    ),
    (
        "testing.rs",
        "use crate::import::read;\nuse crate::rod::Rod;\n\npub struct Lcg;\n",
    ),
];

/// [`CLEAN_TREE`] with `changes` written over it.
fn scratch(changes: &[(&str, &str)]) -> Scratch {
    let dir = tempfile::tempdir().expect("a tempdir");
    let src = dir.path().join("src");
    for (path, text) in CLEAN_TREE.iter().chain(changes) {
        let file = src.join(path);
        fs::create_dir_all(file.parent().unwrap()).unwrap();
        fs::write(&file, text).unwrap();
    }
    Scratch { _dir: dir, src }
}

/// Files written over the clean tree: (path under src/, contents).
type Files = &'static [(&'static str, &'static str)];

/// A case's name, its files, and the problems the check must report, in order.
type UpwardCase = (&'static str, Files, &'static [&'static str]);

/// One way of naming a higher layer each, over the clean tree, with the exact problems the
/// check must report.
const UPWARD_CASES: &[UpwardCase] = &[
    (
        "a plain use",
        &[("rod.rs", "use crate::geom::A;\nuse crate::job::X;\n")],
        &["src/rod.rs:2: `rod` (layer 2) uses `crate::job::X` (layer 8)"],
    ),
    (
        "a grouped use",
        &[("design.rs", "use crate::{geom::A, job::B};\n")],
        &["src/design.rs:1: `design` (layer 4) uses `crate::job::B` (layer 8)"],
    ),
    (
        "a multi-line group",
        &[(
            "import.rs",
            "use crate::{\n    design::design,\n    stages::S,\n};\n",
        )],
        &["src/import.rs:3: `import` (layer 5) uses `crate::stages::S` (layer 6)"],
    ),
    (
        "a nested group",
        &[(
            "design.rs",
            "use crate::{\n    linkage::Linkage,\n    stages::{a, b as c},\n};\n",
        )],
        &[
            "src/design.rs:3: `design` (layer 4) uses `crate::stages::a` (layer 6)",
            "src/design.rs:3: `design` (layer 4) uses `crate::stages::b` (layer 6)",
        ],
    ),
    (
        "a super::super path that leaves the module",
        &[(
            "linkage/joint.rs",
            "use super::Linkage;\nuse super::super::job::X;\n",
        )],
        &["src/linkage/joint.rs:2: `linkage` (layer 3) uses `crate::job::X` (layer 8) \
           (written `super::super::job::X`)"],
    ),
    (
        "an inline expression path",
        &[(
            "stages/deploy.rs",
            "pub fn run() {\n    crate::job::f();\n}\n",
        )],
        &["src/stages/deploy.rs:2: `stages` (layer 6) uses `crate::job::f` (layer 8)"],
    ),
    (
        "a pub use re-export",
        &[(
            "stages/mod.rs",
            "pub mod deploy;\n\npub use crate::export::Table;\n",
        )],
        &["src/stages/mod.rs:3: `stages` (layer 6) uses `crate::export::Table` (layer 7)"],
    ),
    (
        "geom using solve (a type path)",
        &[("geom/shared.rs", "pub struct Point(pub crate::solve::Newton);\n")],
        &["src/geom/shared.rs:1: `geom` (layer 1) uses `crate::solve::Newton` (layer 1)"],
    ),
    (
        "solve using geom",
        &[("solve.rs", "use crate::geom::A;\n\npub struct Newton;\n")],
        &["src/solve.rs:1: `solve` (layer 1) uses `crate::geom::A` (layer 1)"],
    ),
    (
        "a cfg(test) module of linkage using stages (its own file)",
        &[(
            "linkage/tests.rs",
            "use crate::import::read;\nuse crate::stages::deploy;\n",
        )],
        &["src/linkage/tests.rs:2: `linkage` (layer 3) uses `crate::stages::deploy` (layer 6) \
           in test code, which may use its own and lower layers and `import` only"],
    ),
    (
        "an inline cfg(test) module of linkage using stages",
        &[(
            "linkage/mod.rs",
            "pub mod joint;\n\npub struct Linkage;\n\n#[cfg(test)]\nmod tests;\n\n\
             #[cfg(test)]\nmod more_tests {\n    fn t() {\n        crate::stages::a();\n    }\n}\n",
        )],
        &["src/linkage/mod.rs:11: `linkage` (layer 3) uses `crate::stages::a` (layer 6) \
           in test code, which may use its own and lower layers and `import` only"],
    ),
    (
        "a cfg(test) item using stages",
        &[("rod.rs", "#[cfg(test)]\nuse crate::stages::S;\n")],
        &["src/rod.rs:2: `rod` (layer 2) uses `crate::stages::S` (layer 6) in test code, \
           which may use its own and lower layers and `import` only"],
    ),
    (
        "a tests.rs declared without cfg(test) using import",
        &[
            ("linkage/mod.rs", "pub mod joint;\n\npub struct Linkage;\n\nmod tests;\n"),
            ("linkage/tests.rs", "use crate::import::read;\n"),
        ],
        &["src/linkage/tests.rs:1: `linkage` (layer 3) uses `crate::import::read` (layer 5)"],
    ),
    (
        "a path inside a macro call",
        &[(
            "export.rs",
            "pub fn show() {\n    println!(\"{:?}\", crate::job::f());\n}\n",
        )],
        &["src/export.rs:2: `export` (layer 7) uses `crate::job::f` (layer 8)"],
    ),
    (
        "a use group inside a macro call",
        &[(
            "export.rs",
            "macro_rules! imports {\n    () => {\n        use $crate::{stages::S, job::X};\n    };\n}\n",
        )],
        &["src/export.rs:3: `export` (layer 7) uses `crate::job::X` (layer 8)"],
    ),
    (
        "a string path in an attribute",
        &[(
            "rod.rs",
            "#[derive(Deserialize)]\npub struct Rod {\n    #[serde(with = \"crate::job::codec\")]\n    \
             pub x: f64,\n}\n",
        )],
        &["src/rod.rs:3: `rod` (layer 2) uses `crate::job::codec` (layer 8)"],
    ),
    (
        "a glob of the crate root",
        &[("geom/mod.rs", "pub mod a;\npub mod shared;\n\nuse super::*;\n")],
        &["src/geom/mod.rs:4: `geom` (layer 1) uses `crate::*` (written `super::*`), a glob of \
           the crate root that names every layer"],
    ),
    (
        "a #[path] module file",
        &[
            ("rod.rs", "#[path = \"rod_extra.rs\"]\nmod extra;\n"),
            ("rod_extra.rs", "\nuse crate::job::X;\n"),
        ],
        &["src/rod_extra.rs:2: `rod` (layer 2) uses `crate::job::X` (layer 8)"],
    ),
    (
        "test support in non-test code",
        &[("rod.rs", "use crate::testing::Lcg;\n")],
        &["src/rod.rs:1: `rod` (layer 2) uses `crate::testing::Lcg`, test support, outside \
           test code"],
    ),
    (
        "a file no mod declaration reaches",
        &[("geom/orphan.rs", "use crate::job::X;\n")],
        &["src/geom/orphan.rs: no `mod` declaration from lib.rs or main.rs reaches this file, \
           so its layer is unknown"],
    ),
    (
        "a top-level module outside the table",
        &[
            (
                "lib.rs",
                "pub mod geom;\npub mod solve;\npub mod rod;\npub mod linkage;\npub mod design;\n\
                 pub mod import;\npub mod stages;\npub mod export;\npub mod job;\n\
                 #[cfg(test)]\nmod testing;\npub mod extra;\n",
            ),
            ("extra.rs", "use crate::job::X;\n"),
        ],
        &["src/extra.rs: module `extra` is in no layer of LAYERS in tests/layers.rs"],
    ),
];

/// Each upward reference fails the check on its own, with its own message.
#[test]
fn every_way_of_naming_a_higher_layer_fails() {
    let mut wrong = Vec::new();
    for (name, changes, expected) in UPWARD_CASES {
        let tree = scratch(changes);
        let checked = check_tree(&tree.src);
        if checked.problems != *expected {
            wrong.push(format!(
                "{name}: expected\n    {}\n  got\n    {}",
                expected.join("\n    "),
                checked.problems.join("\n    ")
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "{} of {} cases:\n{}",
        wrong.len(),
        UPWARD_CASES.len(),
        wrong.join("\n")
    );
}

/// Trees that keep the order: the clean tree, and test modules of `linkage` reading fixtures
/// through `import`.
const PASSING_CASES: &[(&str, Files)] = &[
    ("the clean tree", &[]),
    (
        "a cfg(test) module of linkage (its own file) using import",
        &[(
            "linkage/tests.rs",
            "use crate::import::read;\n\nfn t() {\n    crate::import::read();\n}\n",
        )],
    ),
    (
        "an inline cfg(all(test, …)) module of linkage using import",
        &[(
            "linkage/mod.rs",
            "pub mod joint;\n\npub struct Linkage;\n\n#[cfg(test)]\nmod tests;\n\n\
             #[cfg(all(test, feature = \"x\"))]\nmod more_tests {\n    use crate::import::read;\n}\n",
        )],
    ),
    (
        "a cfg(test) function of rod using import",
        &[(
            "rod.rs",
            "pub struct Rod;\n\n#[cfg(test)]\nfn fixture() {\n    crate::import::read();\n}\n",
        )],
    ),
];

#[test]
fn trees_that_keep_the_order_pass() {
    for (name, changes) in PASSING_CASES {
        let tree = scratch(changes);
        let checked = check_tree(&tree.src);
        assert!(
            checked.problems.is_empty(),
            "{name}:\n{}",
            checked.problems.join("\n")
        );
        assert_eq!(checked.files, CLEAN_TREE.len(), "{name}: every file parsed");
        assert!(checked.references >= 20, "{name}: {}", checked.references);
    }
}

//! Plugins and the registry of what they contribute. Plugins are crates linked at build time:
//! their problem types register themselves with typetag (so a config can name them), and a
//! [`Plugin`] value describes them and their bundled configs for `mtpilco list`.

/// What a plugin contributes.
pub trait Plugin: Sync {
    fn name(&self) -> &'static str;
    fn description(&self) -> &'static str;
    /// The problem types it registers (the `type` of an experiment's `[problem]`).
    fn problems(&self) -> &'static [&'static str];
    /// Its systems, by name, with a line each.
    fn systems(&self) -> &'static [(&'static str, &'static str)];
    /// Bundled experiment files (`mtpilco learn <name>`): (name, TOML text).
    fn configs(&self) -> &'static [(&'static str, &'static str)];
    /// Bundled files its own subcommand runs, not experiments: (name, the command that
    /// runs it), e.g. the exoskeleton's scenarios.
    fn scenarios(&self) -> &'static [(&'static str, &'static str)] {
        &[]
    }
}

/// The plugins of a build.
#[derive(Default)]
pub struct Registry {
    plugins: Vec<&'static dyn Plugin>,
}

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a plugin; a second plugin of the same name is refused.
    pub fn register(&mut self, plugin: &'static dyn Plugin) -> crate::Result<()> {
        if self.plugins.iter().any(|p| p.name() == plugin.name()) {
            return Err(crate::Error::Invalid {
                what: format!("plugin {}", plugin.name()),
                reason: "is registered twice".into(),
            });
        }
        self.plugins.push(plugin);
        Ok(())
    }

    pub fn plugins(&self) -> &[&'static dyn Plugin] {
        &self.plugins
    }

    /// A bundled config by name, with the plugin that ships it.
    pub fn config(&self, name: &str) -> Option<(&'static dyn Plugin, &'static str)> {
        self.plugins.iter().find_map(|p| p.configs().iter().find(|(n, _)| *n == name).map(|(_, text)| (*p, *text)))
    }
}

/// The names registered for a typetag trait (`T` = `dyn CostConfig`, `dyn Problem`, …): what
/// this build actually links, plugins included. typetag keeps its registry private; serde's
/// refusal of an unknown name lists the known ones, so that list is read.
pub fn registered<T: ?Sized>() -> Vec<String>
where
    Box<T>: serde::de::DeserializeOwned,
{
    let probe = serde_json::json!({ "type": "\u{1}" });
    match serde_json::from_value::<Box<T>>(probe) {
        Ok(_) => vec![],
        Err(e) => names_in_refusal(&e.to_string()),
    }
}

/// The names between backticks after the first (the unknown name itself) in serde's
/// "unknown variant `x`, expected `a` or `b`" / "expected one of `a`, `b`, `c`".
fn names_in_refusal(message: &str) -> Vec<String> {
    message.split('`').skip(1).step_by(2).skip(1).map(str::to_string).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_registered_names_are_read_from_serdes_refusal() {
        assert_eq!(names_in_refusal("unknown variant `\u{1}`, expected `a` or `b-c`"), ["a", "b-c"]);
        assert_eq!(names_in_refusal("unknown variant `\u{1}`, expected one of `a`, `b`, `c`"), ["a", "b", "c"]);
        assert_eq!(names_in_refusal("unknown variant `\u{1}`, expected `only`"), ["only"]);
        assert!(names_in_refusal("unknown variant `\u{1}`, there are no variants").is_empty());
        let costs = registered::<dyn crate::learn::components::CostConfig>();
        assert!(costs.contains(&"saturating".to_string()) && costs.contains(&"quadratic".to_string()), "{costs:?}");
        let optimizers = registered::<dyn crate::optim::Optimizer>();
        assert_eq!(optimizers, ["conjugate-gradient", "lbfgs"]);
    }
}

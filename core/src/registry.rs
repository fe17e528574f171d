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
    /// Bundled config files: (name, TOML text).
    fn configs(&self) -> &'static [(&'static str, &'static str)];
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

//! The error of a setting that is wrong, shared by the laws ([`crate::law::LawError`]) and the
//! simulator ([`crate::sim::SimError`]): it names the setting as campaign files spell it, and
//! [`SettingError::naming`] lets a caller name it its own way (a command line, its flag).

/// A setting that is wrong, and why.
#[derive(Debug, thiserror::Error)]
pub enum SettingError {
    /// A value outside its rule.
    #[error("{name} must be {rule}, got {value}")]
    Rule {
        name: &'static str,
        rule: &'static str,
        value: f64,
    },
    /// A setting wrong for a reason of its own: `name`, then the message.
    #[error("{name} {message}")]
    Param { name: &'static str, message: String },
    /// Wrong in a way no one setting is to blame for.
    #[error("{0}")]
    Invalid(String),
}

impl SettingError {
    /// The text with the setting it is about named by `name_of`.
    pub fn naming(&self, name_of: impl Fn(&str) -> String) -> String {
        match self {
            SettingError::Rule { name, rule, value } => {
                format!("{} must be {rule}, got {value}", name_of(name))
            }
            SettingError::Param { name, message } => format!("{} {message}", name_of(name)),
            SettingError::Invalid(text) => text.clone(),
        }
    }
}

//! A cursor over a JSON object's members, after tokio mini-redis's `Parse`:
//! each read takes a member out and checks it, and every refusal names the
//! member by its path (`observation.width`) in the words of the Python
//! server's errors, which serde's own messages cannot give.

use serde_json::{Map, Value as Json};

use super::problem::ApiProblem;

pub(crate) struct Fields {
    members: Map<String, Json>,
    /// The enclosing object's path and a dot, or nothing at the top.
    prefix: &'static str,
}

impl Fields {
    /// `members` within `known`: an unknown one is refused first.
    pub fn new(
        members: Map<String, Json>,
        known: &[&str],
        prefix: &'static str,
    ) -> Result<Self, ApiProblem> {
        if let Some(name) = members.keys().find(|k| !known.contains(&k.as_str())) {
            return Err(ApiProblem::field(
                &format!("{prefix}{name}"),
                format!("unknown field {prefix}{name}"),
            ));
        }
        Ok(Fields { members, prefix })
    }

    /// `invalid_request` for the member `name`: "`path` `rule`".
    pub fn refuse(&self, name: &str, rule: &str) -> ApiProblem {
        let path = format!("{}{name}", self.prefix);
        ApiProblem::field(&path, format!("{path} {rule}"))
    }

    /// The member as it came, if there.
    pub fn take(&mut self, name: &str) -> Option<Json> {
        self.members.remove(name)
    }

    /// An integer in `[low, high]`, `None` when absent; `null` is refused
    /// (the field has a default of its own).
    pub fn int(
        &mut self,
        name: &str,
        low: u64,
        high: Option<u64>,
    ) -> Result<Option<u64>, ApiProblem> {
        let Some(value) = self.take(name) else {
            return Ok(None);
        };
        match value
            .as_u64()
            .filter(|x| *x >= low && high.is_none_or(|h| *x <= h))
        {
            Some(x) => Ok(Some(x)),
            None => {
                let range = high.map_or(format!(">= {low}"), |h| format!("[{low}, {h}]"));
                Err(self.refuse(name, &format!("must be an integer {range}")))
            }
        }
    }

    /// As [`Fields::int`], with `null` the same as absent.
    pub fn nullable_int(
        &mut self,
        name: &str,
        low: u64,
        high: Option<u64>,
    ) -> Result<Option<u64>, ApiProblem> {
        if self.members.get(name) == Some(&Json::Null) {
            self.take(name);
            return Ok(None);
        }
        self.int(name, low, high)
    }

    /// One of `choices` by its name; the first when absent.
    pub fn choice<T: Copy>(&mut self, name: &str, choices: &[(&str, T)]) -> Result<T, ApiProblem> {
        let Some(value) = self.take(name) else {
            return Ok(choices[0].1);
        };
        let found = value
            .as_str()
            .and_then(|s| choices.iter().find(|(n, _)| *n == s));
        match found {
            Some((_, choice)) => Ok(*choice),
            None => {
                let names: Vec<&str> = choices.iter().map(|(n, _)| *n).collect();
                Err(self.refuse(name, &format!("must be one of {}", names.join(", "))))
            }
        }
    }

    /// A boolean, false when absent.
    pub fn bool(&mut self, name: &str) -> Result<bool, ApiProblem> {
        match self.take(name) {
            None => Ok(false),
            Some(Json::Bool(b)) => Ok(b),
            Some(_) => Err(self.refuse(name, "must be a boolean")),
        }
    }

    /// An object, empty when absent; `null` is refused.
    pub fn object(&mut self, name: &str) -> Result<Map<String, Json>, ApiProblem> {
        match self.take(name) {
            None => Ok(Map::new()),
            Some(Json::Object(o)) => Ok(o),
            Some(_) => Err(self.refuse(name, "must be an object")),
        }
    }
}

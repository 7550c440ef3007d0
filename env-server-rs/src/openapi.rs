//! `GET /v1/openapi.json`: protocol/openapi.yaml itself, as JSON.

const OPENAPI_YAML: &str = include_str!("../../protocol/openapi.yaml");

pub(crate) fn document() -> Result<Vec<u8>, String> {
    let document: serde_json::Value = serde_norway::from_str(OPENAPI_YAML)
        .map_err(|e| format!("openapi.yaml does not parse: {e}"))?;
    serde_json::to_vec(&document).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_document_is_the_yaml_file() {
        let json: serde_json::Value = serde_json::from_slice(&super::document().unwrap()).unwrap();
        assert!(json["openapi"].as_str().unwrap().starts_with("3.1"));
        assert!(json["paths"]["/v1/instances/{instance_id}/step"]["post"].is_object());
        assert!(json["paths"]["/v1/health"]["get"]["responses"]["200"].is_object());
    }
}

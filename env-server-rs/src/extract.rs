//! The routes' extractors: a path segment, and a body read within the limits
//! (body.rs) into a request type (requests.rs); each refusal is the
//! problem+json of PROTOCOL.md, not axum's plain-text rejection.

use std::sync::Arc;

use axum::extract::{FromRequest, FromRequestParts, Path, Request};
use axum::http::request::Parts;
use serde_json::{Map, Value as Json};

use super::body::json_object;
use super::problem::ApiProblem;
use super::routes::App;
use protocol::types::Limits;

/// The route's one path parameter: an instance id or an env id.
pub(crate) struct Id(pub String);

impl<S: Send + Sync> FromRequestParts<S> for Id {
    type Rejection = ApiProblem;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiProblem> {
        Path::<String>::from_request_parts(parts, state)
            .await
            .map(|Path(id)| Id(id))
            .map_err(|e| ApiProblem::invalid_request(format!("bad path: {e}")))
    }
}

/// A request type read from a body's JSON object.
pub(crate) trait FromBody: Sized {
    /// An empty body reads as `{}`.
    const EMPTY_IS_OBJECT: bool = false;

    fn from_body(body: Map<String, Json>, limits: &Limits) -> Result<Self, ApiProblem>;
}

/// The body as `T`.
pub(crate) struct Body<T>(pub T);

impl<T: FromBody> FromRequest<Arc<App>> for Body<T> {
    type Rejection = ApiProblem;

    async fn from_request(request: Request, app: &Arc<App>) -> Result<Self, ApiProblem> {
        let (parts, body) = request.into_parts();
        let limit = app.limits.max_body_bytes;
        let object = json_object(
            &parts.headers,
            body,
            limit,
            app.body_timeout,
            T::EMPTY_IS_OBJECT,
        )
        .await?;
        T::from_body(object, &app.limits).map(Body)
    }
}

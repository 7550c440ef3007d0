openapi: 3.1.0
jsonSchemaDialect: https://spec.openapis.org/oas/3.1/dialect/base
info:
  title: env-server
  version: "1.1"
  summary: Gymnasium, dm_control and robot tasks served over HTTP/JSON.
  description: |
    Machine-readable form of `protocol/PROTOCOL.md` (wire protocol 1.1, the
    `protocol_version` a server of it reports; `protocol/CHANGELOG.md` says
    what each version added). Where the two disagree, that is a bug in one
    of them.

    All bodies are JSON (`application/json`, UTF-8); errors are
    `application/problem+json` (RFC 9457) with a stable `code`. A request
    body must be sent as `Content-Type: application/json` (at most a
    `charset=utf-8` parameter); otherwise a POST is a 415
    `unsupported_media_type` problem. Requests without a body need no
    Content-Type.

    Three responses are not attached to each operation and hold for every path:
    an unknown path is a 404 `not_found` problem (`#/components/responses/NotFound`),
    a known path with a method it does not have is a 405 `method_not_allowed`
    problem (`#/components/responses/MethodNotAllowed`), and a request whose
    `Host` header the server does not answer (by default only `localhost`,
    `127.0.0.1` and `[::1]`, any port; more with `--allow-host`) is a 421
    `host_not_allowed` problem (`#/components/responses/HostNotAllowed`),
    checked first, `/v1/health` included. A request that is not valid HTTP/1.1
    (malformed request line or header, bad framing) is a 400 `invalid_request`
    problem on any path, and the connection is closed. So is a request whose
    head does not arrive within `limits.header_timeout_s`, or whose body not
    within `limits.body_timeout_s` after it: a 408 `request_timeout` problem
    (`#/components/responses/RequestTimeout`). A connection over
    `limits.max_connections` is answered a 503 `too_many_connections` problem
    (`#/components/responses/TooManyConnections`) and closed; a request still
    in flight when a shutdown's grace period (`limits.shutdown_timeout_s`) ends
    is a 503 `shutting_down` problem. Any response over
    `budget.response_bytes.cap` is a 413 `response_too_large` problem
    (`#/components/responses/ResponseTooLarge`) instead.

    Requests to one instance are served one at a time, in arrival order. No
    request, however malformed, may crash the server or change another
    instance; a request that fails with a 4xx changes nothing.

    Paths are exactly those below: one with a trailing slash (`/v1/info/`)
    is another path, `not_found`. Clients ignore response members they do
    not know (a minor protocol version may add some). What a server must
    implement and what it may leave out is in PROTOCOL.md, "Required and
    optional"; this document describes the project's Python server, which
    implements all of it.
  license:
    name: Apache-2.0
    identifier: Apache-2.0
servers:
  - url: http://127.0.0.1:8000
    description: default local server (`python -m env_server serve`)
security:
  - {}
  - bearerAuth: []
tags:
  - name: server
  - name: envs
  - name: instances
paths:
  /v1/health:
    get:
      operationId: health
      tags: [server]
      summary: Liveness; never needs the token.
      security: []
      responses:
        "200":
          description: The server is up.
          content:
            application/json:
              schema:
                type: object
                required: [status]
                properties:
                  status:
                    const: ok
                additionalProperties: false
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/info:
    get:
      operationId: getInfo
      tags: [server]
      summary: Versions, limits and settings of this server.
      responses:
        "200":
          description: Server information.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/ServerInfo"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/openapi.json:
    get:
      operationId: getOpenapi
      tags: [server]
      summary: This document, as JSON.
      responses:
        "200":
          description: The OpenAPI document of the protocol the server speaks (protocol/openapi.yaml).
          content:
            application/json:
              schema:
                type: object
                required: [openapi, info, paths]
                properties:
                  openapi: {type: string, pattern: "^3\\.1\\."}
                  info:
                    type: object
                    required: [version]
                  paths: {type: object}
        "401":
          $ref: "#/components/responses/Unauthorized"
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/envs:
    get:
      operationId: listEnvs
      tags: [envs]
      summary: Every env id this server offers.
      responses:
        "200":
          description: The envs on the allowlist.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/EnvList"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/envs/{env_id}:
    get:
      operationId: getEnv
      tags: [envs]
      summary: One env, with its spaces (builds the env once with default kwargs).
      parameters:
        - $ref: "#/components/parameters/EnvId"
      responses:
        "200":
          description: The env's spec.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/EnvSpec"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          description: "`unknown_env`: not on the allowlist or not known."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemUnknownEnv"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"
  /v1/instances:
    post:
      operationId: createInstance
      tags: [instances]
      summary: Make an env (or a vector of `num_envs` copies).
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/CreateInstance"
            examples:
              cartpole:
                value: {env_id: CartPole-v1, seed: 42}
      responses:
        "201":
          description: The new instance.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Instance"
        "400":
          $ref: "#/components/responses/InvalidRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          description: "`unknown_env`: not on the allowlist or not known."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemUnknownEnv"
        "413":
          description: "`body_too_large`, or `over_budget`: this create alone passes a cap of the server's budget (see `budget` in the body)."
          content:
            application/problem+json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/ProblemBodyTooLarge"
                  - $ref: "#/components/schemas/ProblemOverBudget"
                discriminator:
                  propertyName: code
                  mapping:
                    body_too_large: "#/components/schemas/ProblemBodyTooLarge"
                    over_budget: "#/components/schemas/ProblemOverBudget"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          description: "`invalid_kwargs` or `pixels_unsupported`."
          content:
            application/problem+json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/ProblemInvalidKwargs"
                  - $ref: "#/components/schemas/ProblemPixelsUnsupported"
                discriminator:
                  propertyName: code
                  mapping:
                    invalid_kwargs: "#/components/schemas/ProblemInvalidKwargs"
                    pixels_unsupported: "#/components/schemas/ProblemPixelsUnsupported"
        "429":
          description: "`too_many_instances`: `limits.max_instances` are open (or being built); `budget_full`: the open instances hold so much of a cap of the budget that this create does not fit now."
          content:
            application/problem+json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/ProblemTooManyInstances"
                  - $ref: "#/components/schemas/ProblemBudgetFull"
                discriminator:
                  propertyName: code
                  mapping:
                    too_many_instances: "#/components/schemas/ProblemTooManyInstances"
                    budget_full: "#/components/schemas/ProblemBudgetFull"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"
    get:
      operationId: listInstances
      tags: [instances]
      summary: The open instances.
      responses:
        "200":
          description: Every open instance.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/InstanceList"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/instances/{instance_id}:
    parameters:
      - $ref: "#/components/parameters/InstanceId"
    get:
      operationId: getInstance
      tags: [instances]
      summary: One instance.
      responses:
        "200":
          description: The instance.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Instance"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "500":
          $ref: "#/components/responses/ServerError"
    delete:
      operationId: deleteInstance
      tags: [instances]
      summary: Close an instance and forget it.
      responses:
        "204":
          description: Closed; no body.
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "500":
          $ref: "#/components/responses/ServerError"
  /v1/instances/{instance_id}/reset:
    parameters:
      - $ref: "#/components/parameters/InstanceId"
    post:
      operationId: reset
      tags: [instances]
      summary: Start a new episode (every copy of a vector instance).
      requestBody:
        description: Both fields are optional; an empty body is read as `{}`.
        required: false
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/Reset"
            examples:
              seeded:
                value: {seed: 7}
      responses:
        "200":
          description: The first observation.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/ResetResult"
        "400":
          $ref: "#/components/responses/InvalidRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "409":
          description: "`instance_broken`."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemInstanceBroken"
        "413":
          $ref: "#/components/responses/BodyTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          description: "`invalid_options`: the env refused the options; the instance is left `needs_reset`, not broken."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemInvalidOptions"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"
  /v1/instances/{instance_id}/step:
    parameters:
      - $ref: "#/components/parameters/InstanceId"
    post:
      operationId: step
      tags: [instances]
      summary: Take one action (one per copy for a vector instance).
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/Step"
            examples:
              discrete:
                value: {action: 1}
      responses:
        "200":
          description: What the step gave.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/StepResult"
        "400":
          $ref: "#/components/responses/InvalidRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "409":
          description: "`not_reset`, `episode_ended` or `instance_broken`; the instance is unchanged."
          content:
            application/problem+json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/ProblemNotReset"
                  - $ref: "#/components/schemas/ProblemEpisodeEnded"
                  - $ref: "#/components/schemas/ProblemInstanceBroken"
                discriminator:
                  propertyName: code
                  mapping:
                    not_reset: "#/components/schemas/ProblemNotReset"
                    episode_ended: "#/components/schemas/ProblemEpisodeEnded"
                    instance_broken: "#/components/schemas/ProblemInstanceBroken"
        "413":
          $ref: "#/components/responses/BodyTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          description: "`invalid_action`: wrong type, shape, out of bounds or not finite."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemInvalidAction"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"
  /v1/instances/{instance_id}/render:
    parameters:
      - $ref: "#/components/parameters/InstanceId"
    get:
      operationId: render
      tags: [instances]
      summary: The current RGB frame of one copy.
      parameters:
        - name: index
          in: query
          required: false
          description: Which copy of a vector instance (0 for a single env).
          schema:
            type: integer
            minimum: 0
            default: 0
      responses:
        "200":
          description: A uint8 `[H, W, 3]` frame.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Frame"
        "400":
          $ref: "#/components/responses/InvalidRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "409":
          $ref: "#/components/responses/NotResetOrBroken"
        "422":
          description: "`pixels_unsupported`: the env cannot render."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemPixelsUnsupported"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"
  /v1/instances/{instance_id}/q_star:
    parameters:
      - $ref: "#/components/parameters/InstanceId"
    get:
      operationId: qStar
      tags: [instances]
      summary: Exact optimal action values of the instance's own layout (grid world).
      parameters:
        - name: gamma
          in: query
          required: true
          description: Discount factor.
          schema:
            type: number
            minimum: 0
            exclusiveMaximum: 1
          example: 0.9
      responses:
        "200":
          description: Q* by value iteration.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/QStar"
        "400":
          $ref: "#/components/responses/InvalidRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/UnknownInstance"
        "409":
          description: "`instance_broken` (Q* needs no reset)."
          content:
            application/problem+json:
              schema:
                $ref: "#/components/schemas/ProblemInstanceBroken"
        "422":
          description: "`no_q_star`: the env has no Q*; `q_star_too_costly`: value iteration at this gamma on this grid would pass `limits.q_star_max_work` (the instance stays usable)."
          content:
            application/problem+json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/ProblemNoQStar"
                  - $ref: "#/components/schemas/ProblemQStarTooCostly"
                discriminator:
                  propertyName: code
                  mapping:
                    no_q_star: "#/components/schemas/ProblemNoQStar"
                    q_star_too_costly: "#/components/schemas/ProblemQStarTooCostly"
        "500":
          $ref: "#/components/responses/ServerError"
        "504":
          $ref: "#/components/responses/EnvTimeout"

components:
  securitySchemes:
    bearerAuth:
      type: http
      scheme: bearer
      description: |
        Needed on every route but `/v1/health` when the server was started
        with a token (`ENV_SERVER_TOKEN`, or `--token`, which `ps` shows to
        every user); without a token the server needs none
        (`ServerInfo.auth_required`). The scheme name is case-insensitive.

  parameters:
    EnvId:
      name: env_id
      in: path
      required: true
      description: |
        An env id, percent-encoded as one path segment (slashes too:
        `dm_control%2Freacher%2Feasy`).
      schema:
        type: string
      examples:
        gymnasium:
          value: CartPole-v1
        dm_control:
          value: dm_control/reacher/easy
    InstanceId:
      name: instance_id
      in: path
      required: true
      description: The id the server gave the instance.
      schema:
        type: string
      example: 3f9c2a7d1b0e4c55

  headers:
    WWWAuthenticate:
      required: true
      description: "`Bearer` (RFC 6750)."
      schema:
        type: string
        pattern: "^Bearer"
    Allow:
      required: true
      description: The methods the path has (RFC 9110).
      schema:
        type: string

  responses:
    InvalidRequest:
      description: "`invalid_request`: body not JSON or not an object; a missing, unknown or mistyped field; a bad query parameter; no Host header or two."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemInvalidRequest"
    Unauthorized:
      description: "`unauthorized`: token missing or wrong."
      headers:
        WWW-Authenticate:
          $ref: "#/components/headers/WWWAuthenticate"
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemUnauthorized"
    UnknownInstance:
      description: "`unknown_instance`: never made, closed, or reaped."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemUnknownInstance"
    NotResetOrBroken:
      description: "`not_reset` (no reset yet) or `instance_broken`."
      content:
        application/problem+json:
          schema:
            oneOf:
              - $ref: "#/components/schemas/ProblemNotReset"
              - $ref: "#/components/schemas/ProblemInstanceBroken"
            discriminator:
              propertyName: code
              mapping:
                not_reset: "#/components/schemas/ProblemNotReset"
                instance_broken: "#/components/schemas/ProblemInstanceBroken"
    BodyTooLarge:
      description: "`body_too_large`: body over `limits.max_body_bytes`."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemBodyTooLarge"
    UnsupportedMediaType:
      description: "`unsupported_media_type`: the Content-Type is not `application/json` (at most `; charset=utf-8`), or a body came without one."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemUnsupportedMediaType"
    HostNotAllowed:
      description: "`host_not_allowed`: the Host header is not one this server answers (any path)."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemHostNotAllowed"
    ServerError:
      description: "`env_error` (the env raised; the instance becomes broken), `worker_died` (a worker process of an async vector instance died; the instance becomes broken) or `internal_error` (a bug in the server)."
      content:
        application/problem+json:
          schema:
            oneOf:
              - $ref: "#/components/schemas/ProblemEnvError"
              - $ref: "#/components/schemas/ProblemWorkerDied"
              - $ref: "#/components/schemas/ProblemInternalError"
            discriminator:
              propertyName: code
              mapping:
                env_error: "#/components/schemas/ProblemEnvError"
                worker_died: "#/components/schemas/ProblemWorkerDied"
                internal_error: "#/components/schemas/ProblemInternalError"
    EnvTimeout:
      description: "`env_timeout`: the env call did not return within `limits.call_timeout_s`; the instance is now broken (its worker processes killed), or for a create, nothing was made."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemEnvTimeout"
    RequestTimeout:
      description: "`request_timeout`: the request head or body did not arrive in time (any path); the connection is closed."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemRequestTimeout"
    TooManyConnections:
      description: "`too_many_connections`: the server has `limits.max_connections` open (any path); the connection is closed."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemTooManyConnections"
    ResponseTooLarge:
      description: "`response_too_large`: the answer would pass `budget.response_bytes.cap` (any path)."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemResponseTooLarge"
    NotFound:
      description: "`not_found`: no such route (any path not listed here)."
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemNotFound"
    MethodNotAllowed:
      description: "`method_not_allowed`: the path exists, the method does not."
      headers:
        Allow:
          $ref: "#/components/headers/Allow"
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/ProblemMethodNotAllowed"

  schemas:
    # ------------------------------------------------------------------ tensors
    Dtype:
      type: string
      enum: [bool, int8, int16, int32, int64, uint8, uint16, uint32, uint64, float16, float32, float64]
    IntegerDtype:
      type: string
      enum: [int8, int16, int32, int64, uint8, uint16, uint32, uint64]
    Shape:
      description: Non-negative dimensions; `[]` is a scalar.
      type: array
      items:
        type: integer
        minimum: 0
    NonFinite:
      type: string
      enum: [inf, "-inf", nan]
    Float:
      description: A float; non-finite values are the strings `"inf"`, `"-inf"`, `"nan"`.
      anyOf:
        - type: number
        - $ref: "#/components/schemas/NonFinite"
    Tensor:
      description: |
        An array: `dtype`, `shape` and exactly one of `data` (elements in C order;
        booleans for `bool`; non-finite floats as strings) or `b64` (standard
        base64 of the raw little-endian bytes in C order; `bool` is one byte per
        element).
      type: object
      required: [dtype, shape]
      properties:
        dtype:
          $ref: "#/components/schemas/Dtype"
        shape:
          $ref: "#/components/schemas/Shape"
        data:
          type: array
          items:
            anyOf:
              - type: number
              - type: boolean
              - $ref: "#/components/schemas/NonFinite"
        b64:
          type: string
          contentEncoding: base64
          pattern: "^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$"
      additionalProperties: false
      oneOf:
        - required: [data]
        - required: [b64]
      allOf:
        - if:
            required: [dtype]
            properties: {dtype: {const: bool}}
          then:
            properties: {data: {items: {type: boolean}}}
          else:
            properties: {data: {items: {$ref: "#/components/schemas/Float"}}}
        - if:
            required: [dtype]
            properties: {dtype: {$ref: "#/components/schemas/IntegerDtype"}}
          then:
            properties: {data: {items: {type: integer}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: int8}}
          then:
            properties: {data: {items: {minimum: -128, maximum: 127}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: int16}}
          then:
            properties: {data: {items: {minimum: -32768, maximum: 32767}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: int32}}
          then:
            properties: {data: {items: {minimum: -2147483648, maximum: 2147483647}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: int64}}
          then:
            properties: {data: {items: {minimum: -9223372036854775808, maximum: 9223372036854775807}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: uint8}}
          then:
            properties: {data: {items: {minimum: 0, maximum: 255}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: uint16}}
          then:
            properties: {data: {items: {minimum: 0, maximum: 65535}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: uint32}}
          then:
            properties: {data: {items: {minimum: 0, maximum: 4294967295}}}
        - if:
            required: [dtype]
            properties: {dtype: {const: uint64}}
          then:
            properties: {data: {items: {minimum: 0, maximum: 18446744073709551615}}}
      examples:
        - {dtype: float32, shape: [4], data: [0.01, -0.2, inf, 0.0]}
        - {dtype: uint8, shape: [2, 2], b64: AAECAw==}

    # ------------------------------------------------------------------- spaces
    Space:
      description: A gymnasium space; one to one onto `gymnasium.spaces.{Discrete, Box, MultiDiscrete, MultiBinary, Dict, Tuple}`.
      oneOf:
        - $ref: "#/components/schemas/DiscreteSpace"
        - $ref: "#/components/schemas/BoxSpace"
        - $ref: "#/components/schemas/MultiDiscreteSpace"
        - $ref: "#/components/schemas/MultiBinarySpace"
        - $ref: "#/components/schemas/DictSpace"
        - $ref: "#/components/schemas/TupleSpace"
      discriminator:
        propertyName: type
        mapping:
          discrete: "#/components/schemas/DiscreteSpace"
          box: "#/components/schemas/BoxSpace"
          multi_discrete: "#/components/schemas/MultiDiscreteSpace"
          multi_binary: "#/components/schemas/MultiBinarySpace"
          dict: "#/components/schemas/DictSpace"
          tuple: "#/components/schemas/TupleSpace"
    DiscreteSpace:
      type: object
      required: [type, n, start]
      properties:
        type: {const: discrete}
        n: {type: integer, minimum: 1}
        start: {type: integer}
      additionalProperties: false
    BoxSpace:
      description: "`low`/`high` have the box's full shape and its dtype; unbounded sides are `\"-inf\"`/`\"inf\"` elements."
      type: object
      required: [type, shape, dtype, low, high]
      properties:
        type: {const: box}
        shape: {$ref: "#/components/schemas/Shape"}
        dtype: {$ref: "#/components/schemas/Dtype"}
        low: {$ref: "#/components/schemas/Tensor"}
        high: {$ref: "#/components/schemas/Tensor"}
      additionalProperties: false
    MultiDiscreteSpace:
      type: object
      required: [type, nvec, start, dtype]
      properties:
        type: {const: multi_discrete}
        nvec: {$ref: "#/components/schemas/Tensor"}
        start: {$ref: "#/components/schemas/Tensor"}
        dtype: {$ref: "#/components/schemas/IntegerDtype"}
      additionalProperties: false
    MultiBinarySpace:
      type: object
      required: [type, shape]
      properties:
        type: {const: multi_binary}
        shape: {$ref: "#/components/schemas/Shape"}
      additionalProperties: false
    DictSpace:
      description: Keeps the key order of the gymnasium space.
      type: object
      required: [type, spaces]
      properties:
        type: {const: dict}
        spaces:
          type: object
          additionalProperties: {$ref: "#/components/schemas/Space"}
      additionalProperties: false
    TupleSpace:
      type: object
      required: [type, spaces]
      properties:
        type: {const: tuple}
        spaces:
          type: array
          items: {$ref: "#/components/schemas/Space"}
      additionalProperties: false

    # ------------------------------------------------------------------- values
    Value:
      description: |
        A value of a space as the server writes it: discrete -> integer;
        box, multi_discrete, multi_binary -> Tensor of the space's shape and
        dtype; dict -> object with the same keys; tuple -> array. Batched
        (vector) values follow `gymnasium.vector.utils.batch_space`.
      anyOf:
        - type: integer
        - $ref: "#/components/schemas/Tensor"
        - type: object
          additionalProperties: {$ref: "#/components/schemas/Value"}
        - type: array
          items: {$ref: "#/components/schemas/Value"}
    ActionValue:
      description: |
        A value of the action space as a client may send it: a Value, or a
        plain JSON number or nested JSON list where a tensor is expected (read
        with the space's dtype, shape checked).
      anyOf:
        - type: number
        - $ref: "#/components/schemas/Tensor"
        - type: object
          additionalProperties: {$ref: "#/components/schemas/ActionValue"}
        - type: array
          items:
            anyOf:
              - type: boolean
              - $ref: "#/components/schemas/ActionValue"
    InfoValue:
      anyOf:
        - type: number
        - type: boolean
        - type: string
        - type: "null"
        - type: array
          items: {$ref: "#/components/schemas/InfoValue"}
        - type: object
          additionalProperties: {$ref: "#/components/schemas/InfoValue"}
    Info:
      description: |
        Gymnasium's info dict: numbers, booleans, strings, null, nested objects
        and lists; numpy arrays become Tensors; anything else its `repr` string.
        Vector infos keep gymnasium's layout (`key` and its `_key` mask).
        dm_control envs add `discount`.
      type: object
      additionalProperties: {$ref: "#/components/schemas/InfoValue"}
    RewardRange:
      type: array
      prefixItems:
        - $ref: "#/components/schemas/Float"
        - $ref: "#/components/schemas/Float"
      minItems: 2
      maxItems: 2
    KwargValue:
      description: A keyword argument's value (see `KwargSpec.type`).
      anyOf:
        - type: number
        - type: boolean
        - type: string
        - type: array
          items: {type: number}
        - $ref: "#/components/schemas/Cells"
    Cells:
      description: A list of `[row, col]` pairs.
      type: array
      items:
        type: array
        prefixItems:
          - {type: integer}
          - {type: integer}
        minItems: 2
        maxItems: 2

    # ------------------------------------------------------------------- server
    ServerInfo:
      type: object
      required: [protocol_version, server_version, versions, limits, auth_required, autoreset_mode]
      properties:
        protocol_version:
          description: "`MAJOR` or `MAJOR.MINOR`: a minor version only adds, so a client refuses only another major version."
          type: string
          pattern: "^1(\\.[0-9]+)?$"
        server_version: {type: string}
        versions:
          description: |
            Open: the names and versions of what the server is built on, none
            required. The Python server lists python, numpy, gymnasium, mujoco
            and dm_control, null for a package not installed; another server
            lists its own (`rust`, `axum`, ...).
          type: object
          additionalProperties:
            type: [string, "null"]
        limits:
          description: The per-request limits and the clock (optional; the Python server sends all); every timeout is in seconds, 0 means none.
          type: object
          required: [max_instances, max_num_envs, max_body_bytes, idle_timeout_s]
          properties:
            max_instances: {type: integer, minimum: 1}
            max_num_envs:
              description: The most copies of a vector instance; 1 for a server that offers no vector instance of more than one copy.
              type: integer
              minimum: 1
            max_body_bytes: {type: integer, minimum: 1}
            idle_timeout_s: {type: number, minimum: 0, description: 0 means never.}
            q_star_max_work: {type: integer, minimum: 1, description: "Most value-iteration work of one Q*, in cells x sweeps."}
            max_connections: {type: integer, minimum: 1}
            env_threads: {type: integer, minimum: 1, description: "Most env calls running at once (each instance's on a thread of its own)."}
            call_timeout_s: {type: number, minimum: 0, description: "Deadline of one env call (build, reset, step, render, Q*, close)."}
            header_timeout_s: {type: number, minimum: 0}
            body_timeout_s: {type: number, minimum: 0}
            keep_alive_timeout_s: {type: number, minimum: 0}
            shutdown_timeout_s: {type: number, minimum: 0}
          additionalProperties: false
        budget:
          description: Optional; the Python server sends it.
          $ref: "#/components/schemas/Budget"
        auth_required: {type: boolean}
        autoreset_mode: {const: next_step}
      additionalProperties: false

    Budget:
      description: |
        Server-wide caps over all open instances, and what they use now. A
        create is costed before it is built (copies x frame bytes x frame
        stack; worker processes: its copies, when async) and again once built
        (its real observation space), and refused when it would pass a cap.
        `requested` appears only in an `over_budget` or `budget_full` problem.
      type: object
      required: [observation_bytes, instances, response_bytes]
      properties:
        observation_bytes: {$ref: "#/components/schemas/BudgetItem"}
        worker_processes:
          description: "Only from a server that runs envs in worker processes (the Python server's async vector instances)."
          $ref: "#/components/schemas/BudgetItem"
        instances: {$ref: "#/components/schemas/BudgetItem"}
        env_threads:
          description: "Only in `/v1/info`: how many env calls may run at once, and how many threads are in one now (timed-out calls still in theirs included)."
          $ref: "#/components/schemas/BudgetItem"
        response_bytes:
          description: "A step's observations, base64-encoded, plus 256 KiB for the rest, must fit under the cap; so must any response."
          type: object
          required: [cap]
          properties:
            cap: {type: integer, minimum: 1}
            requested: {type: integer, minimum: 0}
          additionalProperties: false
      additionalProperties: false
    BudgetItem:
      type: object
      required: [cap, used]
      properties:
        cap: {type: integer, minimum: 1}
        used: {type: integer, minimum: 0}
        requested: {type: integer, minimum: 0}
      additionalProperties: false

    # --------------------------------------------------------------------- envs
    KwargSpec:
      description: |
        A keyword argument an env takes. `default` is null where the env's own
        default applies (e.g. a dm_control task's time limit).
      type: object
      required: [type, default, description]
      properties:
        type:
          type: string
          enum: [int, float, bool, str, int_list, float_list, cells]
        default:
          anyOf:
            - $ref: "#/components/schemas/KwargValue"
            - type: "null"
        description: {type: string}
        minimum: {type: number}
        maximum: {type: number}
        choices:
          type: array
          items: {$ref: "#/components/schemas/KwargValue"}
      additionalProperties: false
      allOf:
        - if: {properties: {type: {const: int}}}
          then: {properties: {default: {type: [integer, "null"]}, choices: {items: {type: integer}}}}
        - if: {properties: {type: {const: float}}}
          then: {properties: {default: {type: [number, "null"]}, choices: {items: {type: number}}}}
        - if: {properties: {type: {const: bool}}}
          then: {properties: {default: {type: [boolean, "null"]}, choices: {items: {type: boolean}}}}
        - if: {properties: {type: {const: str}}}
          then: {properties: {default: {type: [string, "null"]}, choices: {items: {type: string}}}}
        - if: {properties: {type: {const: int_list}}}
          then: {properties: {default: {anyOf: [{type: "null"}, {type: array, items: {type: integer}}]}}}
        - if: {properties: {type: {const: float_list}}}
          then: {properties: {default: {anyOf: [{type: "null"}, {type: array, items: {type: number}}]}}}
        - if: {properties: {type: {const: cells}}}
          then: {properties: {default: {anyOf: [{type: "null"}, {$ref: "#/components/schemas/Cells"}]}}}
    EnvSummaryFields:
      type: object
      required: [id, source, description, kwargs, supports_pixels, has_q_star]
      properties:
        id: {type: string, minLength: 1}
        source:
          description: Open; where the env comes from. The Python server's are `gymnasium`, `dm_control` and `project`; other servers name their own.
          type: string
          minLength: 1
          examples: [gymnasium, dm_control, project]
        description: {type: string}
        kwargs:
          description: The only keyword arguments `CreateInstance.kwargs` may carry.
          type: object
          additionalProperties: {$ref: "#/components/schemas/KwargSpec"}
        supports_pixels: {type: boolean}
        has_q_star: {type: boolean}
    EnvSummary:
      allOf:
        - $ref: "#/components/schemas/EnvSummaryFields"
      unevaluatedProperties: false
    EnvSpec:
      description: An EnvSummary plus what needs the env built once (default kwargs, state observations).
      allOf:
        - $ref: "#/components/schemas/EnvSummaryFields"
      required: [observation_space, action_space, max_episode_steps, reward_range]
      properties:
        observation_space: {$ref: "#/components/schemas/Space"}
        action_space: {$ref: "#/components/schemas/Space"}
        max_episode_steps:
          description: null when there is no time limit.
          type: [integer, "null"]
          minimum: 1
        reward_range: {$ref: "#/components/schemas/RewardRange"}
        render_fps:
          $ref: "#/components/schemas/RenderFps"
      unevaluatedProperties: false
    RenderFps:
      description: |
        Optional. The env's frames per second (gymnasium's `metadata["render_fps"]`,
        which a client's gymnasium.Env declares); null when the env cannot render
        or declares none.
      type: [number, "null"]
      exclusiveMinimum: 0
    EnvList:
      type: object
      required: [envs]
      properties:
        envs:
          type: array
          items: {$ref: "#/components/schemas/EnvSummary"}
      additionalProperties: false

    # ---------------------------------------------------------------- instances
    ObservationConfig:
      type: object
      properties:
        mode:
          description: "`state` (the env's own), `pixels` (uint8 `[height, width, 3]`, `[height, width]` when grayscale, leading `frame_stack` axis when > 1) or `both` (dict `{state, pixels}`)."
          type: string
          enum: [state, pixels, both]
          default: state
        width: {type: integer, minimum: 1, maximum: 1024, default: 84}
        height: {type: integer, minimum: 1, maximum: 1024, default: 84}
        grayscale: {type: boolean, default: false}
        frame_stack:
          description: "`k > 1` stacks the last `k` observations (padded with the reset observation): each array gets a leading axis of `k`."
          type: integer
          minimum: 1
          maximum: 16
          default: 1
        flatten:
          description: For dict observations, concatenate the numeric entries, in key order, into one float32 box (images are kept apart).
          type: boolean
          default: false
      additionalProperties: false
    CreateInstance:
      type: object
      required: [env_id]
      properties:
        env_id:
          type: string
          examples: [CartPole-v1, dm_control/reacher/easy]
        seed:
          description: Seeds the action space; used by the first reset that carries no seed.
          type: [integer, "null"]
          minimum: 0
          default: null
        kwargs:
          description: Only the env's declared kwargs (`EnvSummary.kwargs`).
          type: object
          additionalProperties: {$ref: "#/components/schemas/KwargValue"}
          default: {}
        num_envs:
          description: null for a single env (unbatched values); N >= 1 (at most `limits.max_num_envs`) for a vector instance.
          type: [integer, "null"]
          minimum: 1
          default: null
        vectorization:
          description: Ignored for a single env.
          type: string
          enum: [auto, sync, async]
          default: auto
        observation:
          $ref: "#/components/schemas/ObservationConfig"
        tensor_encoding:
          description: "`json` and `base64` force one form; `auto` is the server's choice for each tensor (the Python server: `data` for at most 32 elements, `b64` otherwise). Clients accept both forms."
          type: string
          enum: [auto, json, base64]
          default: auto
      additionalProperties: false
    Instance:
      type: object
      required:
        - instance_id
        - env_id
        - kwargs
        - num_envs
        - vectorization
        - observation_space
        - action_space
        - max_episode_steps
        - reward_range
        - status
        - episode_steps
        - created_at
        - last_used_at
        - idle_timeout_s
        - autoreset_mode
      properties:
        instance_id: {type: string, minLength: 1}
        env_id: {type: string, minLength: 1}
        kwargs:
          description: The full resolved set (defaults filled in; null where the env's own default applies).
          type: object
          additionalProperties:
            anyOf:
              - $ref: "#/components/schemas/KwargValue"
              - type: "null"
        num_envs:
          type: [integer, "null"]
          minimum: 1
        vectorization:
          type: string
          enum: [none, sync, async]
        observation_space:
          description: The space of one copy.
          $ref: "#/components/schemas/Space"
        action_space:
          description: The space of one copy.
          $ref: "#/components/schemas/Space"
        max_episode_steps:
          type: [integer, "null"]
          minimum: 1
        reward_range: {$ref: "#/components/schemas/RewardRange"}
        status:
          type: string
          enum: [needs_reset, running, broken]
        episode_steps: {type: integer, minimum: 0}
        created_at: {type: number}
        last_used_at: {type: number}
        idle_timeout_s: {type: number, minimum: 0, description: 0 means never.}
        autoreset_mode: {const: next_step}
        render_fps:
          $ref: "#/components/schemas/RenderFps"
      additionalProperties: false
      allOf:
        - if:
            properties: {num_envs: {type: "null"}}
          then:
            properties: {vectorization: {const: none}}
          else:
            properties: {vectorization: {enum: [sync, async]}}
    InstanceList:
      type: object
      required: [instances]
      properties:
        instances:
          type: array
          items: {$ref: "#/components/schemas/Instance"}
      additionalProperties: false
    Seed:
      type: [integer, "null"]
      minimum: 0
    Reset:
      type: object
      properties:
        seed:
          description: "An int (copy i of a vector instance gets seed + i), null, or for a vector instance a list of N ints or nulls."
          anyOf:
            - $ref: "#/components/schemas/Seed"
            - type: array
              items: {$ref: "#/components/schemas/Seed"}
        options:
          description: |
            Passed to the env's reset. An env that refuses them (raises
            TypeError, ValueError or AssertionError) makes the reset a 422
            `invalid_options`; the instance is then `needs_reset`, not broken.
          type: [object, "null"]
      additionalProperties: false
    ResetResult:
      type: object
      required: [observation, info]
      properties:
        observation: {$ref: "#/components/schemas/Value"}
        info: {$ref: "#/components/schemas/Info"}
      additionalProperties: false
    Step:
      type: object
      required: [action]
      properties:
        action: {$ref: "#/components/schemas/ActionValue"}
      additionalProperties: false
    SingleStepResult:
      description: Exactly gymnasium's step results.
      type: object
      required: [observation, reward, terminated, truncated, info]
      properties:
        observation: {$ref: "#/components/schemas/Value"}
        reward: {$ref: "#/components/schemas/Float"}
        terminated: {type: boolean}
        truncated: {type: boolean}
        info: {$ref: "#/components/schemas/Info"}
      additionalProperties: false
    VectorStepResult:
      description: |
        Batched results under next-step autoreset: a copy with `autoreset[i]`
        true ignored its action, reset, and returns the new episode's first
        observation with reward 0 and both flags false; that step is not a
        transition.
      type: object
      required: [observation, reward, terminated, truncated, autoreset, info]
      properties:
        observation: {$ref: "#/components/schemas/Value"}
        reward:
          description: float64 `[N]`.
          allOf:
            - $ref: "#/components/schemas/Tensor"
          properties:
            dtype: {const: float64}
            shape:
              type: array
              minItems: 1
              maxItems: 1
        terminated: {type: array, items: {type: boolean}, minItems: 1}
        truncated: {type: array, items: {type: boolean}, minItems: 1}
        autoreset: {type: array, items: {type: boolean}, minItems: 1}
        info: {$ref: "#/components/schemas/Info"}
      additionalProperties: false
    StepResult:
      oneOf:
        - $ref: "#/components/schemas/SingleStepResult"
        - $ref: "#/components/schemas/VectorStepResult"
    Frame:
      type: object
      required: [frame]
      properties:
        frame:
          description: uint8 `[H, W, 3]`.
          allOf:
            - $ref: "#/components/schemas/Tensor"
          properties:
            dtype: {const: uint8}
            shape:
              type: array
              prefixItems:
                - {type: integer, minimum: 1}
                - {type: integer, minimum: 1}
                - {const: 3}
              minItems: 3
              maxItems: 3
      additionalProperties: false
    QStar:
      type: object
      required: [gamma, actions, observations, q, cells, terminal]
      properties:
        gamma: {type: number, minimum: 0, exclusiveMaximum: 1}
        actions:
          type: array
          items: {type: string}
          minItems: 1
        observations:
          description: float32 `[S, obs_dim]`, the observation in each free cell.
          allOf:
            - $ref: "#/components/schemas/Tensor"
          properties:
            dtype: {const: float32}
            shape: {type: array, minItems: 2, maxItems: 2}
        q:
          description: float64 `[S, A]`.
          allOf:
            - $ref: "#/components/schemas/Tensor"
          properties:
            dtype: {const: float64}
            shape: {type: array, minItems: 2, maxItems: 2}
        cells:
          description: int64 `[S, 2]` (row, col).
          allOf:
            - $ref: "#/components/schemas/Tensor"
          properties:
            dtype: {const: int64}
            shape:
              type: array
              prefixItems:
                - {type: integer}
                - {const: 2}
              minItems: 2
              maxItems: 2
        terminal:
          description: "`[S]`, marks the goal."
          type: array
          items: {type: boolean}
      additionalProperties: false

    # ----------------------------------------------------------------- problems
    ProblemCode:
      type: string
      enum:
        - invalid_request
        - unauthorized
        - not_found
        - unknown_env
        - unknown_instance
        - method_not_allowed
        - request_timeout
        - episode_ended
        - not_reset
        - instance_broken
        - body_too_large
        - over_budget
        - response_too_large
        - unsupported_media_type
        - host_not_allowed
        - invalid_kwargs
        - invalid_options
        - invalid_action
        - pixels_unsupported
        - no_q_star
        - q_star_too_costly
        - too_many_instances
        - budget_full
        - env_error
        - worker_died
        - internal_error
        - too_many_connections
        - shutting_down
        - env_timeout
    ProblemBase:
      description: RFC 9457 problem details with a stable `code`; `type` is `urn:env-server:problem:<code>`.
      type: object
      required: [type, title, status, code, detail]
      properties:
        type: {type: string, pattern: "^urn:env-server:problem:[a-z_]+$"}
        title: {type: string, minLength: 1}
        status: {type: integer, minimum: 400, maximum: 599}
        code: {$ref: "#/components/schemas/ProblemCode"}
        detail: {type: string}
    Problem:
      description: Any problem the server sends; the members beyond the five common ones depend on `code`.
      oneOf:
        - $ref: "#/components/schemas/ProblemInvalidRequest"
        - $ref: "#/components/schemas/ProblemUnauthorized"
        - $ref: "#/components/schemas/ProblemNotFound"
        - $ref: "#/components/schemas/ProblemUnknownEnv"
        - $ref: "#/components/schemas/ProblemUnknownInstance"
        - $ref: "#/components/schemas/ProblemMethodNotAllowed"
        - $ref: "#/components/schemas/ProblemRequestTimeout"
        - $ref: "#/components/schemas/ProblemEpisodeEnded"
        - $ref: "#/components/schemas/ProblemNotReset"
        - $ref: "#/components/schemas/ProblemInstanceBroken"
        - $ref: "#/components/schemas/ProblemBodyTooLarge"
        - $ref: "#/components/schemas/ProblemOverBudget"
        - $ref: "#/components/schemas/ProblemResponseTooLarge"
        - $ref: "#/components/schemas/ProblemUnsupportedMediaType"
        - $ref: "#/components/schemas/ProblemHostNotAllowed"
        - $ref: "#/components/schemas/ProblemInvalidKwargs"
        - $ref: "#/components/schemas/ProblemInvalidOptions"
        - $ref: "#/components/schemas/ProblemInvalidAction"
        - $ref: "#/components/schemas/ProblemPixelsUnsupported"
        - $ref: "#/components/schemas/ProblemNoQStar"
        - $ref: "#/components/schemas/ProblemQStarTooCostly"
        - $ref: "#/components/schemas/ProblemTooManyInstances"
        - $ref: "#/components/schemas/ProblemBudgetFull"
        - $ref: "#/components/schemas/ProblemEnvError"
        - $ref: "#/components/schemas/ProblemWorkerDied"
        - $ref: "#/components/schemas/ProblemInternalError"
        - $ref: "#/components/schemas/ProblemTooManyConnections"
        - $ref: "#/components/schemas/ProblemShuttingDown"
        - $ref: "#/components/schemas/ProblemEnvTimeout"
      discriminator:
        propertyName: code
        mapping:
          invalid_request: "#/components/schemas/ProblemInvalidRequest"
          unauthorized: "#/components/schemas/ProblemUnauthorized"
          not_found: "#/components/schemas/ProblemNotFound"
          unknown_env: "#/components/schemas/ProblemUnknownEnv"
          unknown_instance: "#/components/schemas/ProblemUnknownInstance"
          method_not_allowed: "#/components/schemas/ProblemMethodNotAllowed"
          request_timeout: "#/components/schemas/ProblemRequestTimeout"
          episode_ended: "#/components/schemas/ProblemEpisodeEnded"
          not_reset: "#/components/schemas/ProblemNotReset"
          instance_broken: "#/components/schemas/ProblemInstanceBroken"
          body_too_large: "#/components/schemas/ProblemBodyTooLarge"
          over_budget: "#/components/schemas/ProblemOverBudget"
          response_too_large: "#/components/schemas/ProblemResponseTooLarge"
          unsupported_media_type: "#/components/schemas/ProblemUnsupportedMediaType"
          host_not_allowed: "#/components/schemas/ProblemHostNotAllowed"
          invalid_kwargs: "#/components/schemas/ProblemInvalidKwargs"
          invalid_options: "#/components/schemas/ProblemInvalidOptions"
          invalid_action: "#/components/schemas/ProblemInvalidAction"
          pixels_unsupported: "#/components/schemas/ProblemPixelsUnsupported"
          no_q_star: "#/components/schemas/ProblemNoQStar"
          q_star_too_costly: "#/components/schemas/ProblemQStarTooCostly"
          too_many_instances: "#/components/schemas/ProblemTooManyInstances"
          budget_full: "#/components/schemas/ProblemBudgetFull"
          env_error: "#/components/schemas/ProblemEnvError"
          worker_died: "#/components/schemas/ProblemWorkerDied"
          internal_error: "#/components/schemas/ProblemInternalError"
          too_many_connections: "#/components/schemas/ProblemTooManyConnections"
          shutting_down: "#/components/schemas/ProblemShuttingDown"
          env_timeout: "#/components/schemas/ProblemEnvTimeout"
    ProblemInvalidRequest:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:invalid_request"}
        status: {const: 400}
        code: {const: invalid_request}
        field: {type: string, description: The offending field, when known.}
      unevaluatedProperties: false
    ProblemUnauthorized:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:unauthorized"}
        status: {const: 401}
        code: {const: unauthorized}
      unevaluatedProperties: false
    ProblemNotFound:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:not_found"}
        status: {const: 404}
        code: {const: not_found}
      unevaluatedProperties: false
    ProblemUnknownEnv:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [env_id]
      properties:
        type: {const: "urn:env-server:problem:unknown_env"}
        status: {const: 404}
        code: {const: unknown_env}
        env_id: {type: string}
      unevaluatedProperties: false
    ProblemUnknownInstance:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id]
      properties:
        type: {const: "urn:env-server:problem:unknown_instance"}
        status: {const: 404}
        code: {const: unknown_instance}
        instance_id: {type: string}
      unevaluatedProperties: false
    ProblemMethodNotAllowed:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [allowed]
      properties:
        type: {const: "urn:env-server:problem:method_not_allowed"}
        status: {const: 405}
        code: {const: method_not_allowed}
        allowed:
          type: array
          items: {type: string, enum: [GET, POST, DELETE, PUT, PATCH, HEAD, OPTIONS]}
          minItems: 1
      unevaluatedProperties: false
    ProblemRequestTimeout:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:request_timeout"}
        status: {const: 408}
        code: {const: request_timeout}
      unevaluatedProperties: false
    ProblemEpisodeEnded:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id]
      properties:
        type: {const: "urn:env-server:problem:episode_ended"}
        status: {const: 409}
        code: {const: episode_ended}
        instance_id: {type: string}
      unevaluatedProperties: false
    ProblemNotReset:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id]
      properties:
        type: {const: "urn:env-server:problem:not_reset"}
        status: {const: 409}
        code: {const: not_reset}
        instance_id: {type: string}
      unevaluatedProperties: false
    ProblemInstanceBroken:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id]
      properties:
        type: {const: "urn:env-server:problem:instance_broken"}
        status: {const: 409}
        code: {const: instance_broken}
        instance_id: {type: string}
      unevaluatedProperties: false
    ProblemBodyTooLarge:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [limit]
      properties:
        type: {const: "urn:env-server:problem:body_too_large"}
        status: {const: 413}
        code: {const: body_too_large}
        limit: {type: integer, minimum: 0}
      unevaluatedProperties: false
    ProblemOverBudget:
      description: This create alone passes a cap of the budget (more than the server would ever hold at once); `budget` says which.
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [budget]
      properties:
        type: {const: "urn:env-server:problem:over_budget"}
        status: {const: 413}
        code: {const: over_budget}
        budget: {$ref: "#/components/schemas/Budget"}
      unevaluatedProperties: false
    ProblemResponseTooLarge:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [limit]
      properties:
        type: {const: "urn:env-server:problem:response_too_large"}
        status: {const: 413}
        code: {const: response_too_large}
        limit: {type: integer, minimum: 1}
      unevaluatedProperties: false
    ProblemUnsupportedMediaType:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:unsupported_media_type"}
        status: {const: 415}
        code: {const: unsupported_media_type}
      unevaluatedProperties: false
    ProblemHostNotAllowed:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [host]
      properties:
        type: {const: "urn:env-server:problem:host_not_allowed"}
        status: {const: 421}
        code: {const: host_not_allowed}
        host: {type: string, description: The Host header as sent.}
      unevaluatedProperties: false
    ProblemInvalidKwargs:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [field]
      properties:
        type: {const: "urn:env-server:problem:invalid_kwargs"}
        status: {const: 422}
        code: {const: invalid_kwargs}
        field: {type: string}
      unevaluatedProperties: false
    ProblemInvalidOptions:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [field, instance_id]
      properties:
        type: {const: "urn:env-server:problem:invalid_options"}
        status: {const: 422}
        code: {const: invalid_options}
        field: {const: options}
        instance_id: {type: string}
      unevaluatedProperties: false
    ProblemInvalidAction:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [field, value, reason, space]
      properties:
        type: {const: "urn:env-server:problem:invalid_action"}
        status: {const: 422}
        code: {const: invalid_action}
        field: {type: string}
        value: {description: The offending value as sent.}
        reason:
          type: string
          enum: [wrong_type, wrong_shape, out_of_bounds, not_finite]
        space: {$ref: "#/components/schemas/Space"}
      unevaluatedProperties: false
    ProblemPixelsUnsupported:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [env_id]
      properties:
        type: {const: "urn:env-server:problem:pixels_unsupported"}
        status: {const: 422}
        code: {const: pixels_unsupported}
        env_id: {type: string}
      unevaluatedProperties: false
    ProblemNoQStar:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [env_id]
      properties:
        type: {const: "urn:env-server:problem:no_q_star"}
        status: {const: 422}
        code: {const: no_q_star}
        env_id: {type: string}
      unevaluatedProperties: false
    ProblemQStarTooCostly:
      description: Refused before it began (its estimate `work` passes `max_work`), or stopped at `max_work` cell-sweeps unconverged; the instance stays usable.
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id, work, max_work]
      properties:
        type: {const: "urn:env-server:problem:q_star_too_costly"}
        status: {const: 422}
        code: {const: q_star_too_costly}
        instance_id: {type: string}
        work: {type: integer, minimum: 0, description: "The estimate, in cells x sweeps."}
        max_work: {type: integer, minimum: 1}
      unevaluatedProperties: false
    ProblemTooManyInstances:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [limit]
      properties:
        type: {const: "urn:env-server:problem:too_many_instances"}
        status: {const: 429}
        code: {const: too_many_instances}
        limit: {type: integer, minimum: 0}
      unevaluatedProperties: false
    ProblemBudgetFull:
      description: The open instances hold so much of a cap that this create does not fit now; it would once others are deleted. `budget` says which.
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [budget]
      properties:
        type: {const: "urn:env-server:problem:budget_full"}
        status: {const: 429}
        code: {const: budget_full}
        budget: {$ref: "#/components/schemas/Budget"}
      unevaluatedProperties: false
    ProblemEnvError:
      description: |
        The env raised: during reset/step/render/q_star (`instance_id`; the
        instance is now broken), or while being built for a create or an
        EnvSpec (`env_id`).
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      oneOf:
        - required: [instance_id]
          not: {required: [env_id]}
        - required: [env_id]
          not: {required: [instance_id]}
      properties:
        type: {const: "urn:env-server:problem:env_error"}
        status: {const: 500}
        code: {const: env_error}
        instance_id: {type: string}
        env_id: {type: string}
        traceback: {type: string, description: Only in debug mode (`--debug`).}
      unevaluatedProperties: false
    ProblemWorkerDied:
      description: |
        A worker process of an async vector instance died (killed, or out of
        memory) during reset/step/render/q_star; the instance is now broken.
        Create a new one: the server itself is fine.
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [instance_id, worker_pids]
      properties:
        type: {const: "urn:env-server:problem:worker_died"}
        status: {const: 500}
        code: {const: worker_died}
        instance_id: {type: string}
        worker_pids: {type: array, items: {type: integer}, minItems: 1}
      unevaluatedProperties: false
    ProblemInternalError:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:internal_error"}
        status: {const: 500}
        code: {const: internal_error}
      unevaluatedProperties: false
    ProblemTooManyConnections:
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [limit]
      properties:
        type: {const: "urn:env-server:problem:too_many_connections"}
        status: {const: 503}
        code: {const: too_many_connections}
        limit: {type: integer, minimum: 1}
      unevaluatedProperties: false
    ProblemShuttingDown:
      description: The server stopped (SIGTERM/SIGINT) while this request was in flight, past `limits.shutdown_timeout_s`.
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      properties:
        type: {const: "urn:env-server:problem:shutting_down"}
        status: {const: 503}
        code: {const: shutting_down}
      unevaluatedProperties: false
    ProblemEnvTimeout:
      description: |
        An env call passed `limits.call_timeout_s`: during reset/step/render/q_star
        (`instance_id`; the instance is now broken and its worker processes
        killed: delete it), or while being built for a create (`env_id`).
      allOf: [{$ref: "#/components/schemas/ProblemBase"}]
      required: [timeout_s]
      oneOf:
        - required: [instance_id]
          not: {required: [env_id]}
        - required: [env_id]
          not: {required: [instance_id]}
      properties:
        type: {const: "urn:env-server:problem:env_timeout"}
        status: {const: 504}
        code: {const: env_timeout}
        instance_id: {type: string}
        env_id: {type: string}
        timeout_s: {type: number, minimum: 0}
      unevaluatedProperties: false

"""Error details of the API: every 4xx answer is ``{"detail": <one of these>}``.

Templates with ``{...}`` fields are filled with :meth:`str.format`; tests assert the constants.
"""

from __future__ import annotations

PLAYER_TOKEN_MISSING = (
    "send your player token in the X-Player-Token header; POST /api/players gives you one"
)
PLAYER_TOKEN_INVALID = "this player token is not known; start a new game with POST /api/players"
NO_TASKS_LEFT = "you have seen every task; thank you for playing"
TASK_NOT_FOUND = "there is no task with this id; fetch one with GET /api/tasks/next"
ENVIRONMENT_NOT_FOUND = "there is no environment {id!r}; GET /api/environments lists them"
UNKNOWN_OBJECTS = (
    "selected names object(s) {unknown} that are not in environment {environment}; "
    "its objects are {objects}"
)
SELECTED_REQUIRED = "outcome 'selected' needs at least one object id in 'selected'"
SELECTED_FORBIDDEN = "outcome {outcome!r} takes an empty 'selected' list"
CLIENT_ID_CONFLICT = (
    "this client_id was already used by another player; make a fresh uuid4 for every submit"
)
RATE_LIMITED = "too many requests from this client; wait {seconds} s and try again"
ADDRESS_RATE_LIMITED = (
    "too many submits from this network address (all its players together); "
    "wait {seconds} s and try again"
)
BODY_TOO_LARGE = "the request body is larger than {limit} bytes; send less"
ADMIN_TOKEN_MISSING = "admin routes need the header 'Authorization: Bearer <admin token>'"
ADMIN_TOKEN_INVALID = "the admin token is wrong"
JOB_NOT_FOUND = "there is no retrain job {id}"
NO_MODEL = "no model is trained yet; start a retrain on the admin page"
IDENTIFY_ONE_SOURCE = "give exactly one of 'environment_id', 'scene' or 'image'"
IDENTIFY_IMAGE_EXTRAS = "'depth' and 'labels' go with 'image' only"
UNKNOWN_SYMBOL_PREFIX = "unknown symbol"
EXPORT_FORMAT = "format must be 'jsonl' or 'csv'"
IMPORT_EMPTY = "the import is empty; upload a JSON Lines file as written by /api/admin/export"
IMPORT_NOT_TEXT = "the import must be UTF-8 JSON Lines as written by /api/admin/export"
VALIDATION = "invalid request: {problems}"
NOT_FOUND = "there is nothing at this address; see /docs for the routes"
METHOD_NOT_ALLOWED = "this route does not take that method; see /docs for the routes"
UNKNOWN_TARGET = (
    "target {target!r} is not an object of environment {environment}; its objects are {objects}"
)
DESCRIPTION_CLIENT_ID_CONFLICT = (
    "this client_id was already used for another description; make a fresh uuid4 for every submit"
)
NO_DESCRIBE_TASK = "there is no environment to describe yet; try again later"

"""VLM package: the HTTP client against a local fake server, prompts, answer
parsers and the VLM route to a TaskSpec. Everything runs on 127.0.0.1, offline.

Most checks are exact (request fields, parsed answers, error text): there is no
numerical slack in a protocol. Timings get generous bounds that only tell
"bounded retry" from "hang" on a loaded 2-core machine."""

from __future__ import annotations

import base64
import logging
import socket
import time

import cv2
import numpy as np
import pytest

from drake_twin.config import load_config
from drake_twin.errors import AdapterUnavailableError, ConfigError, InstructionParseError, VLMError
from drake_twin.vlm import (
    OBJECTS_SCHEMA,
    VLM,
    YES_NO_SCHEMA,
    OpenAIChatClient,
    VLMConfig,
    encode_png,
    material_prompt,
    material_schema,
    objects_prompt,
    outcome_prompt,
    parse_material,
    parse_objects_answer,
    parse_yes_no,
    taskspec_from_vlm,
)
from fake_vlm_server import FakeVLMServer, Reply, chat

KEY = "sk-test-SECRET-0123456789"
ENV = {"TEST_VLM_KEY": KEY}


def _image(rng: np.random.Generator, shape=(12, 16, 3)) -> np.ndarray:
    return rng.integers(0, 256, size=shape, dtype=np.uint8)


def _client(server: FakeVLMServer, *, environ=ENV, **overrides) -> OpenAIChatClient:
    cfg = dict(base_url=server.base_url, model="fake-vl", api_key_env="TEST_VLM_KEY", timeout_s=2.0,
               max_retries=2, retry_backoff_s=0.01, max_tokens=64)
    cfg.update(overrides)
    return OpenAIChatClient(VLMConfig(**cfg), environ=environ)


def _decode_png(data: bytes) -> np.ndarray:
    """Decode with OpenCV (an independent PNG reader), back to RGB / RGBA order."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None, "OpenCV could not decode the PNG"
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB if img.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
    return img


def _decode_data_url(url: str) -> np.ndarray:
    prefix = "data:image/png;base64,"
    assert url.startswith(prefix)
    return _decode_png(base64.b64decode(url[len(prefix):]))


@pytest.fixture
def server():
    with FakeVLMServer() as srv:
        yield srv


def _assert_key_hidden(text: str, caplog):
    assert KEY not in text
    assert all(KEY not in r.getMessage() for r in caplog.records)
    assert KEY not in caplog.text


def test_request_body_headers_and_image(server):
    rng = np.random.default_rng(0)
    img = _image(rng)
    server.replies.append(chat('{"manipulated": ["banana"], "others": ["basket"]}'))
    client = _client(server)
    assert isinstance(client, VLM)
    text = client.ask("which objects?", [img], schema=OBJECTS_SCHEMA)
    assert text == '{"manipulated": ["banana"], "others": ["basket"]}'
    (req,) = server.requests
    assert req.path == "/v1/chat/completions"
    assert req.headers["Authorization"] == f"Bearer {KEY}"
    body = req.body
    assert body["model"] == "fake-vl" and body["max_tokens"] == 64 and body["temperature"] == 0.0
    text_part, image_part = body["messages"][0]["content"]
    assert text_part == {"type": "text", "text": "which objects?"}
    assert image_part["type"] == "image_url"
    # PNG is lossless: the decoded image equals the input exactly (tolerance 0)
    np.testing.assert_array_equal(_decode_data_url(image_part["image_url"]["url"]), img)
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema"
    assert fmt["json_schema"] == {"name": "objects_involved", "schema": OBJECTS_SCHEMA, "strict": True}


def test_no_schema_no_response_format_and_no_key_no_header(server):
    server.replies.append(chat("yes"))
    client = _client(server, environ={})
    assert client.ask("question") == "yes"
    (req,) = server.requests
    assert "response_format" not in req.body
    assert "Authorization" not in req.headers
    assert len(req.body["messages"][0]["content"]) == 1  # text only, no image parts


def test_constructing_the_client_does_not_contact_the_server(server):
    _client(server)
    time.sleep(0.05)  # a stray request would have arrived by now on loopback
    assert server.requests == []


def test_500_then_success_is_retried(server, caplog):
    caplog.set_level(logging.DEBUG, logger="drake_twin")
    server.replies += [Reply(500, {"error": "overloaded"}), Reply(503, "busy"), chat("no")]
    assert _client(server).ask("q") == "no"
    assert len(server.requests) == 3
    assert sum("retrying" in r.getMessage() for r in caplog.records) == 2  # the log was captured
    _assert_key_hidden("", caplog)


def test_429_is_retried(server):
    server.replies += [Reply(429, {"error": {"message": "rate limit"}}, headers={"Retry-After": "0"}), chat("yes")]
    assert _client(server).ask("q") == "yes"
    assert len(server.requests) == 2


def test_retries_are_bounded(server, caplog):
    caplog.set_level(logging.DEBUG, logger="drake_twin")
    server.replies += [Reply(500, "down")] * 5
    with pytest.raises(VLMError) as info:
        _client(server, max_retries=2).ask("q")
    assert len(server.requests) == 3  # 1 try + max_retries
    text = str(info.value)
    assert server.base_url in text and "after 3 attempt(s)" in text and "HTTP 500" in text
    _assert_key_hidden(text, caplog)


def test_401_is_not_retried_and_never_shows_the_key(caplog):
    caplog.set_level(logging.DEBUG, logger="drake_twin")
    with FakeVLMServer([Reply(401, "x")] * 3, echo_authorization=True) as srv:
        with pytest.raises(VLMError) as info:
            _client(srv).ask("q")
        assert len(srv.requests) == 1
    text = str(info.value)
    assert "HTTP 401" in text and "TEST_VLM_KEY was rejected" in text
    assert "bad credentials: Bearer ***" in text  # the server's echo is quoted, redacted
    _assert_key_hidden(text, caplog)


def test_401_without_key_names_the_variable(server):
    server.replies.append(Reply(401, {"error": "missing auth"}))
    with pytest.raises(VLMError) as info:
        _client(server, environ={}).ask("q")
    assert "environment variable TEST_VLM_KEY is not set" in str(info.value)


def test_400_is_not_retried(server):
    server.replies += [Reply(400, {"error": "bad model"}), chat("yes")]
    with pytest.raises(VLMError, match="HTTP 400"):
        _client(server).ask("q")
    assert len(server.requests) == 1


def test_timeout_is_retried_then_fails_in_bounded_time(server):
    server.replies += [Reply(200, "{}", delay_s=0.3)] * 2
    start = time.monotonic()
    with pytest.raises(VLMError) as info:
        _client(server, timeout_s=0.1, max_retries=1).ask("q")
    elapsed = time.monotonic() - start
    assert "no answer within timeout_s=0.1 s" in str(info.value)
    assert len(server.requests) == 2
    # 2 attempts x 0.1 s + 0.01 s backoff; 1.5 s only separates "bounded" from "hung"
    assert elapsed < 1.5


def test_timeout_then_success(server):
    server.replies += [Reply(200, "{}", delay_s=0.3), chat("yes")]
    assert _client(server, timeout_s=0.1).ask("q") == "yes"


@pytest.mark.parametrize("reply, reason", [
    (Reply(200, "this is not json"), "invalid JSON: 'this is not json'"),
    (Reply(200, {"id": "x"}), "without 'choices'"),
    (Reply(200, {"choices": []}), "without 'choices'"),
    (Reply(200, {"choices": [{"message": {"content": None, "refusal": "cannot help"}}]}), "refused: 'cannot help'"),
    (Reply(404, {"error": "no such route"}), "HTTP 404: check vlm.base_url"),
])
def test_malformed_server_answers(server, reply, reason):
    server.replies.append(reply)
    with pytest.raises(VLMError) as info:
        _client(server).ask("q")
    assert reason in str(info.value) and server.base_url in str(info.value)


def test_connection_refused_is_a_clear_error():
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    client = OpenAIChatClient(VLMConfig(base_url=f"http://127.0.0.1:{port}/v1", max_retries=1,
                                        retry_backoff_s=0.01, timeout_s=1.0), environ={})
    with pytest.raises(VLMError, match=r"after 2 attempt\(s\): connection failed"):
        client.ask("q")


def test_hosted_openai_without_key_fails_at_construction():
    with pytest.raises(AdapterUnavailableError, match="set the environment variable OPENAI_API_KEY"):
        OpenAIChatClient(VLMConfig(), environ={})


def test_config_from_yaml_and_bad_values():
    cfg = load_config(VLMConfig, "base_url: http://127.0.0.1:8000/v1\nmodel: qwen2.5-vl\napi_key_env: null\n")
    assert (cfg.base_url, cfg.model, cfg.api_key_env, cfg.max_retries) == ("http://127.0.0.1:8000/v1", "qwen2.5-vl",
                                                                           None, 3)
    with pytest.raises(ConfigError, match="unknown key 'api_key'"):
        load_config(VLMConfig, "api_key: sk-123\n")
    with pytest.raises(ConfigError, match="timeout_s must be > 0"):
        load_config(VLMConfig, "timeout_s: 0\n")
    with pytest.raises(ConfigError, match="base_url must start with http"):
        load_config(VLMConfig, "base_url: localhost:8000\n")


def test_encode_png_round_trips_grey_rgba_and_float():
    rng = np.random.default_rng(1)
    for img in (_image(rng, (5, 7)), _image(rng, (5, 7, 4)), _image(rng, (1, 1, 3))):
        np.testing.assert_array_equal(_decode_png(encode_png(img)), img)
    f = rng.random((4, 6, 3))
    back = _decode_png(encode_png(f)).astype(float) / 255.0
    np.testing.assert_allclose(back, f, atol=0.5 / 255 + 1e-12)  # 8-bit quantisation: half a step
    with pytest.raises(VLMError, match="must be"):
        encode_png(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(VLMError, match="uint8 or finite float"):
        encode_png(np.full((2, 2, 3), np.nan))


def test_prompts_carry_the_papers_questions():
    p = objects_prompt("put the banana into the basket")
    assert p.startswith("What objects in the picture are involved in the task 'put the banana into the basket'? "
                        "Return their names in two categories as directly manipulated objects and other "
                        "interactive objects.")
    assert "'stack the green cube on the yellow cube'" in outcome_prompt("stack the green cube on the yellow cube")
    assert "wood, plastic" in material_prompt("box", ["wood", "plastic"])
    assert material_schema(["wood", "plastic"])["properties"]["material"]["enum"] == ["wood", "plastic"]
    assert YES_NO_SCHEMA["properties"]["answer"]["enum"] == ["yes", "no"]
    with pytest.raises(VLMError, match="distinct names"):
        material_schema(["wood", "wood"])


@pytest.mark.parametrize("text, expected", [
    ('{"manipulated": ["banana"], "others": ["basket"]}', (["banana"], ["basket"])),
    ('```json\n{"manipulated": ["long  cutlery box"], "others": ["box", "box"]}\n```',
     (["long cutlery box"], ["box", "box"])),
    ('{"manipulated": "lemon", "others": []}', (["lemon"], [])),
])
def test_parse_objects_answer(text, expected):
    assert parse_objects_answer(text) == expected


@pytest.mark.parametrize("text, reason", [
    ("The banana and the basket.", "not JSON"),
    ('{"manipulated": ["banana"]}', "missing key 'others'"),
    ('{"manipulated": ["banana"], "others": [], "why": "x"}', "unexpected key 'why'"),
    ('{"manipulated": [], "others": ["basket"]}', "no manipulated object"),
    ('{"manipulated": [3], "others": []}', "list of non-empty names"),
    ('["banana"]', "not a JSON object"),
    ("x" * 1000, "x" * 200 + "..."),  # long answers are quoted truncated
])
def test_parse_objects_answer_rejects(text, reason):
    with pytest.raises(VLMError) as info:
        parse_objects_answer(text)
    assert reason in str(info.value)
    assert len(str(info.value)) < 400


@pytest.mark.parametrize("text, expected", [
    ("yes", True), ("No.", False), ("  YES  ", True), ('{"answer": "no"}', False), ('{"answer": true}', True),
    ('```\n{"answer": "yes"}\n```', True),
])
def test_parse_yes_no(text, expected):
    assert parse_yes_no(text) is expected


@pytest.mark.parametrize("text", ["maybe", "Yes, but the cup is tilted", "", '{"answer": "probably"}', "yes no"])
def test_parse_yes_no_rejects(text):
    with pytest.raises(VLMError, match="yes"):
        parse_yes_no(text)


def test_parse_material():
    valid = ["wood", "plastic", "Ceramic"]
    assert parse_material("Wood.", valid) == "wood"
    assert parse_material('{"material": "ceramic"}', valid) == "Ceramic"
    with pytest.raises(VLMError, match="not one of 'Ceramic', 'plastic', 'wood'"):
        parse_material("metal", valid)
    with pytest.raises(VLMError, match="not one of"):
        parse_material('{"material": "glass"}', valid)


class RecordedVLM:
    """A VLM that answers from a list and counts questions."""

    def __init__(self, *answers: str):
        self.answers = list(answers)
        self.questions: list[tuple[str, int, dict | None]] = []

    def ask(self, prompt, images=(), *, schema=None):
        self.questions.append((prompt, len(images), schema))
        return self.answers.pop(0)


def test_taskspec_from_vlm_names_from_vlm_relation_from_sentence():
    img = np.zeros((4, 4, 3), np.uint8)
    vlm = RecordedVLM('{"manipulated": ["banana"], "others": ["wicker basket"]}')
    spec = taskspec_from_vlm(vlm, img, "put the fruit into the basket")
    assert (spec.manipulated.name, spec.targets[0].name, spec.targets[0].attributes) == ("banana", "basket",
                                                                                       ("wicker",))
    assert spec.relation == "in" and spec.orientation == "any"
    assert vlm.questions[0][1:] == (1, OBJECTS_SCHEMA)


def test_taskspec_from_vlm_completes_refs_from_the_sentence():
    img = np.zeros((4, 4, 3), np.uint8)
    spec = taskspec_from_vlm(RecordedVLM('{"manipulated": ["cup"], "others": ["block"]}'), img,
                             "put the blue cup standing with its opening upside on the right wooden block")
    assert (spec.manipulated.colour, spec.targets[0].qualifier, spec.targets[0].attributes) == ("blue", "right",
                                                                                              ("wooden",))
    assert (spec.relation, spec.orientation) == ("on", "upright")
    bridge = "place the long cutlery box as a bridge on the two boxes"
    spec = taskspec_from_vlm(RecordedVLM('{"manipulated": ["cutlery box"], "others": ["box"]}'), img, bridge)
    assert spec.relation == "bridge" and [t.name for t in spec.targets] == ["box", "box"]
    spec = taskspec_from_vlm(RecordedVLM('{"manipulated": ["cutlery box"], "others": ["left box", "right box"]}'),
                             img, bridge)
    assert [t.qualifier for t in spec.targets] == ["left", "right"]


def test_taskspec_from_vlm_errors():
    img = np.zeros((4, 4, 3), np.uint8)
    vlm = RecordedVLM()
    with pytest.raises(InstructionParseError, match="not a supported action verb"):
        taskspec_from_vlm(vlm, img, "pick up the banana")
    assert vlm.questions == []  # the sentence fails before the VLM is asked
    with pytest.raises(VLMError, match=r"needs 1\. Its answer"):
        taskspec_from_vlm(RecordedVLM('{"manipulated": ["banana"], "others": ["basket", "table"]}'), img,
                          "put the banana into the basket")
    with pytest.raises(VLMError, match="2 manipulated objects"):
        taskspec_from_vlm(RecordedVLM('{"manipulated": ["banana", "lemon"], "others": ["basket"]}'), img,
                          "put the banana into the basket")


def test_taskspec_from_vlm_over_http(server):
    rng = np.random.default_rng(2)
    server.replies.append(chat('{"manipulated": ["yellow cube"], "others": ["blue can"]}'))
    spec = taskspec_from_vlm(_client(server), _image(rng), "put the yellow cube into the blue can")
    assert (spec.manipulated.colour, spec.targets[0].name, spec.relation) == ("yellow", "can", "in")
    assert "put the yellow cube into the blue can" in server.requests[0].body["messages"][0]["content"][0]["text"]

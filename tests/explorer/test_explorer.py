"""The explorer: its JSON API (every request validated) and the page in a real browser.

The browser test drives Debian's ``chromium`` with Playwright (headless, no sandbox); it is
skipped only where neither is installed (``.ci/run`` installs both).
"""

import json
import re
import shutil
import socket
import threading
import time
from pathlib import Path

import jax
import numpy as np
import pytest

fastapi = pytest.importorskip("fastapi")
from conftest import SMALL_NET, reading_policy  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from gpbppo.explorer import episodes  # noqa: E402
from gpbppo.explorer.app import MAX_BODY_BYTES, create_app  # noqa: E402
from gpbppo.networks import init_params  # noqa: E402
from gpbppo.policy import policy_from_params  # noqa: E402
from gpbppo.ppo import PPOConfig  # noqa: E402
from gpbppo.ppo.train import PPO  # noqa: E402

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def small_policy(env_id="gather-2obj", seed=0):
    config = PPOConfig(env_id=env_id, **SMALL_NET)
    ppo = PPO.create(config)
    params = init_params(ppo.network, jax.random.PRNGKey(seed), ppo.env.observation_shape)
    return policy_from_params(config, params, {"file": "small"})


@pytest.fixture(scope="module")
def policy2():
    return small_policy()


@pytest.fixture(scope="module")
def front_csv(tmp_path_factory):
    """A front.csv as ``gpbppo eval front`` writes it (3 rows)."""
    path = tmp_path_factory.mktemp("front") / "front.csv"
    path.write_text(
        "index,preference_0,preference_1,return_mean,return_std,objective_0,objective_1\n"
        "0,1.0,0.0,5,1,5,0.5\n1,0.5,0.5,4,1,4,4\n2,0.0,1.0,5,1,0.5,5\n"
    )
    return path


@pytest.fixture(scope="module")
def client(policy2, front_csv):
    return TestClient(create_app(policy2, "runs/small", front_csv))


def replay(trace):
    """Items and agent at the end, replayed the way the page does."""
    items = np.array(trace["initial"]["items"])
    agent = trace["initial"]["agent"]
    for step in trace["steps"]:
        agent = step["agent"]
        if any(step["reward"]):
            assert items[agent[0], agent[1]] > 0  # a collect steps onto the item it takes
            items[agent[0], agent[1]] = 0
    return items, agent


# ------------------------------------------------------------------------------- API
def test_info_and_front(client):
    info = client.get("/api/info").json()
    assert info["env_id"] == "gather-2obj" and info["num_objectives"] == 2
    assert info["horizon"] == 25 and len(info["walls"]) == 8
    assert np.array(info["region_map"]).max() == 1
    front = client.get("/api/front").json()
    assert front["preferences"] == [[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]]
    assert front["objectives"][1] == [4.0, 4.0] and "front results" in front["source"]


def test_page_and_static_files(client):
    page = client.get("/")
    assert page.status_code == 200 and "gpbppo explorer" in page.text
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/nothing.js").status_code == 404


def test_fixed_episode_is_consistent_and_seeded(client, policy2):
    a = client.post("/api/episode/fixed", json={"preference": [0.3, 0.7], "seed": 4}).json()
    assert a["scenario"] == "fixed" and len(a["steps"]) == 25
    assert all(s["preference"] == [0.3, 0.7] for s in a["steps"])
    rewards = np.array([s["reward"] for s in a["steps"]])
    np.testing.assert_allclose(a["objective_totals"], rewards.sum(0))
    np.testing.assert_allclose(a["steps"][-1]["cumulative"], rewards.sum(0))
    assert a["return"] == pytest.approx(rewards.sum(0) @ [0.3, 0.7])
    initial = np.array(a["initial"]["items"])
    items, _ = replay(a)
    assert (initial > 0).sum() - (items > 0).sum() == rewards.sum()
    b = client.post("/api/episode/fixed", json={"preference": [0.3, 0.7], "seed": 4}).json()
    assert a == b  # reproducible from the seed
    c = client.post("/api/episode/fixed", json={"preference": [0.3, 0.7], "seed": 5}).json()
    assert c["initial"] != a["initial"]
    # the trace is the library's own dynamics: the same episode through time_shift_episode
    same = episodes.time_shift_episode(policy2, [[0.3, 0.7]], 25, 4, scenario="fixed")
    assert same == a


def test_time_shift_episode_switches_every_period(client):
    body = {"sequence": [[1, 0], [0, 1], [0.5, 0.5]], "period": 10, "seed": 1}
    trace = client.post("/api/episode/time-shift", json=body).json()
    prefs = [s["preference"] for s in trace["steps"]]
    assert prefs[:10] == [[1, 0]] * 10 and prefs[10:20] == [[0, 1]] * 10
    assert prefs[20:] == [[0.5, 0.5]] * 5
    rewards = np.array([s["reward"] for s in trace["steps"]])
    assert trace["return"] == pytest.approx((rewards * np.array(prefs)).sum())


def test_region_shift_episode(client):
    trace = client.post("/api/episode/region-shift", json={"lookahead": 1, "seed": 2}).json()
    region_prefs = [[1, 0], [0, 1]]
    for s in trace["steps"]:
        assert s["region"] in (0, 1)
    # with L=1 the agent acts under the preference of the region it stands in
    regions = [trace_region for trace_region in [s["region"] for s in trace["steps"]]]
    assert all(
        trace["steps"][t]["preference"] == region_prefs[regions[t - 1]] for t in range(1, 25)
    )
    rewards = np.array([s["reward"] for s in trace["steps"]])
    weights = np.array([region_prefs[r] for r in regions])
    assert trace["return"] == pytest.approx((rewards * weights).sum())
    longer = client.post("/api/episode/region-shift", json={"lookahead": 5, "rollouts": 3})
    assert longer.status_code == 200


@pytest.mark.parametrize(
    "path, body, status, message",
    [
        ("fixed", {"preference": [0.3, 0.8]}, 422, "sums to 1.1"),
        ("fixed", {"preference": [0.2, 0.3, 0.5]}, 422, "has 3 entries"),
        ("fixed", {"preference": [-0.5, 1.5]}, 422, "negative"),
        ("fixed", {"preference": "0.5,0.5"}, 422, "preference: Input should be a valid list"),
        ("fixed", {}, 422, "preference: Field required"),
        ("fixed", {"preference": [0.5, 0.5], "seed": -1}, 422, "seed: Input should be greater"),
        ("fixed", {"preference": [0.5, 0.5], "colour": 1}, 422, "colour: Extra inputs"),
        ("time-shift", {"sequence": [[1, 0]], "period": 26}, 422, "at most the horizon 25"),
        ("time-shift", {"sequence": [[1, 0], [0.2, 0.2]], "period": 5}, 422, "sequence\\[1\\]"),
        ("time-shift", {"sequence": [], "period": 5}, 422, "sequence: List should have at least"),
        ("region-shift", {"lookahead": 0}, 422, "lookahead: Input should be greater"),
        ("region-shift", {"rollouts": 11}, 422, "rollouts: Input should be less"),
        ("region-shift", {"start": [1, 1]}, 422, "start"),
        ("sideways", {}, 404, "unknown scenario 'sideways'"),
    ],
)
def test_bad_requests_say_what_is_wrong(client, path, body, status, message):
    import re

    response = client.post(f"/api/episode/{path}", json=body)
    assert response.status_code == status
    assert re.search(message, response.json()["detail"]), response.json()


def test_oversized_and_malformed_bodies(client):
    big = json.dumps({"preference": [0.5] * (MAX_BODY_BYTES // 4)})
    response = client.post(
        "/api/episode/fixed", content=big, headers={"content-type": "application/json"}
    )
    assert response.status_code == 413 and "limit" in response.json()["detail"]
    response = client.post("/api/episode/fixed", content=b"{not json")
    assert response.status_code == 400 and "not valid JSON" in response.json()["detail"]


def test_a_chunked_body_is_cut_off_at_the_limit_while_it_is_read(policy2, front_csv):
    """Driven as the server drives the app (ASGI ``receive``, no content-length, 1 KB chunks
    of a 10 MB body): the app answers 413 after reading just past the limit."""
    import asyncio

    app = create_app(policy2, "runs/small", front_csv)
    received, sent = [], []

    async def receive():
        received.append(1)
        return {"type": "http.request", "body": b"[" * 1024, "more_body": len(received) < 10_000}

    async def send(message):
        sent.append(message)

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "POST",
        "scheme": "http",
        "path": "/api/episode/fixed",
        "raw_path": b"/api/episode/fixed",
        "query_string": b"",
        "root_path": "",
        "headers": [(b"transfer-encoding", b"chunked")],
        "client": ("127.0.0.1", 1),
        "server": ("127.0.0.1", 8000),
    }
    asyncio.run(app(scope, receive, send))
    assert sent[0]["status"] == 413
    assert len(received) <= MAX_BODY_BYTES // 1024 + 2  # the rest of the body is never read
    assert b"limit" in b"".join(m.get("body", b"") for m in sent)


@pytest.mark.parametrize(
    "body, message",
    [
        (b'{"preference": [0.5, 0.5], "seed": ' + b"7" * 5000 + b"}", "integer of 5000 digits"),
        (b"[" * 5000 + b"]" * 5000, "nests deeper than 8 levels"),
        (b'{"preference": ' + b"[" * 9 + b"0.5" + b"]" * 9 + b"}", "nests deeper than 8 levels"),
        (b"\xff\xfe", "not UTF-8"),
    ],
)
def test_hostile_bodies_are_400_not_500(client, body, message):
    response = client.post("/api/episode/fixed", content=body)
    assert response.status_code == 400 and message in response.json()["detail"]


@pytest.mark.parametrize(
    "text, message",
    [
        ("a,b\n1,2\n", "lacks the column(s) preference_0, preference_1, objective_0"),
        ("", "has no rows"),
        ("index,preference_0,preference_1,objective_0,objective_1\n0,0.7,0.7,1,1\n", "sums to"),
        (
            "index,preference_0,preference_1,objective_0,objective_1\n0,1,0,nan,1\n",
            "not a finite number",
        ),
        (
            "index,preference_0,preference_1,preference_2,objective_0,objective_1,objective_2\n"
            "0,1,0,0,1,1,1\n",
            "is a front of 3 objectives; this run has 2",
        ),
    ],
)
def test_a_front_file_that_is_not_this_runs_front_is_refused(policy2, tmp_path, text, message):
    from gpbppo.explorer.app import FrontFileError

    path = tmp_path / "front.csv"
    path.write_text(text)
    with pytest.raises(FrontFileError, match=re.escape(message)):
        create_app(policy2, "runs/x", path)


def test_front_measured_when_no_results(policy2):
    app = create_app(small_policy(seed=1), "runs/x")
    front = TestClient(app).get("/api/front").json()
    assert len(front["preferences"]) == 101 and "measured" in front["source"]
    assert np.array(front["objectives"]).shape == (101, 2)


def test_cli_explore_help_and_bad_run(tmp_path, capsys):
    from gpbppo.cli import main

    with pytest.raises(SystemExit):
        main(["explore", "--help"])
    assert "127.0.0.1" in capsys.readouterr().out
    assert main(["explore", str(tmp_path / "missing")]) == 2
    assert "error" in capsys.readouterr().err


# ------------------------------------------------------------------------ the browser
def _serve(app):
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    for _ in range(200):
        if server.started:
            break
        time.sleep(0.05)
    return server, f"http://127.0.0.1:{port}/"


def _browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed")
    return sync_api.sync_playwright()


def _wait_episode(page, after: int) -> int:
    page.wait_for_function(f"Number(document.body.dataset.episode || 0) > {after}", timeout=60000)
    return int(page.evaluate("document.body.dataset.episode"))


def _snapshot(page) -> dict:
    return page.evaluate(
        "({steps: explorer.episode.steps.map(s => s.action), initial: explorer.episode.initial,"
        " highlight: explorer.highlight, preference: explorer.preference,"
        " preferences: explorer.episode.steps.map(s => s.preference)})"
    )


@pytest.mark.parametrize("env_id", ["gather-2obj", "gather-3obj"])
def test_page_in_a_real_browser(env_id, tmp_path, front_csv):
    policy = reading_policy(env_id)  # its actions depend strongly on the preference
    app = create_app(policy, f"runs/small-{env_id}", front_csv if env_id == "gather-2obj" else None)
    server, url = _serve(app)
    errors = []
    try:
        with _browser() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM, headless=True, args=["--no-sandbox"]
            )
            page = browser.new_page(viewport={"width": 1280, "height": 760})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            shown = _wait_episode(page, 0)
            before = _snapshot(page)
            if env_id == "gather-2obj":
                assert before["preference"] == [0.5, 0.5] and before["highlight"] == 1
                page.locator("#pref-slider").fill("100")  # w = [1, 0]
            else:
                box = page.locator("#simplex").bounding_box()
                # the corner of objective 3 (bottom right of the triangle)
                page.mouse.click(box["x"] + box["width"] - 24, box["y"] + box["height"] - 24)
            shown = _wait_episode(page, shown)
            after = _snapshot(page)
            assert after["preference"] != before["preference"]
            assert after["highlight"] != before["highlight"] and after["highlight"] >= 0
            assert after["steps"] != before["steps"]  # the played episode changed
            assert after["initial"] == before["initial"]  # same seed, same reset
            assert all(w == after["preference"] for w in after["preferences"])
            page.screenshot(path=str(tmp_path / f"explorer-{env_id}.png"))
            # the time-shift scenario: the timeline switches at the period
            page.click("#scenario-tabs button[data-scenario='time-shift']")
            shown = _wait_episode(page, shown)
            prefs = _snapshot(page)["preferences"]
            period = int(page.input_value("#ts-period"))
            assert prefs[period - 1] != prefs[period] and len(set(map(tuple, prefs))) == 2
            # a bad sequence shows the server's message
            page.fill("#ts-sequence", "0.5,0.9" if env_id == "gather-2obj" else "0.5,0.9,0")
            page.dispatch_event("#ts-sequence", "change")
            page.wait_for_function("document.getElementById('error').textContent !== ''")
            assert "sums to" in page.text_content("#error")
            page.click("#scenario-tabs button[data-scenario='region-shift']")
            _wait_episode(page, shown)
            browser.close()
    finally:
        server.should_exit = True
    assert not errors
    assert Path(tmp_path / f"explorer-{env_id}.png").stat().st_size > 10_000

"""The web pages rendered by a real browser: the list, a job page with its plots, a sweep page with
its heat map and sortable table, a one-axis sweep's plot, a design search's and a margin search's
pages. Each page's screenshot is written where
the test prints."""

from __future__ import annotations

from pathlib import Path

from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions as ec
from selenium.webdriver.support.ui import WebDriverWait

import seasim


def shoot(browser, shots: Path, name: str) -> None:
    # The whole page: the window grows to the document's height.
    height = browser.execute_script("return document.documentElement.scrollHeight")
    browser.set_window_size(1600, max(900, min(int(height) + 40, 4000)))
    path = shots / f"{name}.png"
    browser.save_screenshot(str(path))
    print(f"screenshot: {path}")


def rendered_width(browser, css: str) -> float:
    return browser.execute_script(
        "const e = document.querySelector(arguments[0]); return e ? e.getBoundingClientRect().width : 0;",
        css,
    )


def test_list_job_and_sweep_pages_render(server, browser, shots):
    with seasim.Client(server.url) as client:
        job = client.submit({"name": "paper, 3 s", "duration_s": 3.0})
        grid = client.sweep({
            "name": "c x k2",
            "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}},
            "axes": [{"path": "gains.c", "range": {"start": 2, "stop": 40, "num": 4, "log": True}},
                     {"path": "gains.k2", "range": {"start": 1, "stop": 50, "num": 3, "log": True}}],
        })
        line = client.sweep({
            "name": "k2",
            "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}},
            "axes": [{"path": "gains.k2", "values": [1, 2, 5, 10, 20, 50]}],
        })
        end = job.wait(timeout=300)
        grid_end = grid.wait(timeout=300)
        line.wait(timeout=300)
    wait = WebDriverWait(browser, 30)

    # The list: both sweeps and every job, each linked.
    browser.get(server.url + "/")
    wait.until(ec.presence_of_element_located((By.ID, "jobs")))
    assert len(browser.find_elements(By.CSS_SELECTOR, "#jobs tr")) == 1 + 1 + 12 + 6
    assert len(browser.find_elements(By.CSS_SELECTOR, "#sweeps tr")) == 1 + 2
    assert browser.find_elements(By.CSS_SELECTOR, f'a[href="/jobs/{job.id}"]')
    shoot(browser, shots, "index")

    # The job page: its plots drawn, every metric, the links.
    browser.find_element(By.CSS_SELECTOR, f'a[href="/jobs/{job.id}"]').click()
    wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "#plot svg")))
    assert rendered_width(browser, "#plot svg") > 600
    lines = browser.find_elements(By.CSS_SELECTOR, "#plot svg polyline")
    assert len(lines) >= 3, "phi_d, phi and e are drawn"
    # Every metric but the motor's four, which a run on the reduced plant does not have.
    shown = len(seasim.METRIC_KEYS) - len(seasim.MOTOR_METRIC_KEYS)
    assert len(browser.find_elements(By.CSS_SELECTOR, "#metrics tr")) == shown
    rms = end["result"]["metrics"]["rms_error_rad"]
    table = dict(line.rsplit(" ", 1) for line in browser.find_element(By.ID, "metrics").text.splitlines())
    assert float(table["rms_error_rad"]) == float(f"{rms:.4e}")
    rerun = browser.find_element(By.ID, "open-in-rerun").get_attribute("href")
    assert rerun.endswith(f"%2Fv1%2Fjobs%2F{job.id}%2Frecording.rrd")
    shoot(browser, shots, "job")

    # The grid's page: a heat map with a cell per point, and the table sorted by a click.
    browser.get(f"{server.url}/sweeps/{grid.id}")
    wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "#plot svg")))
    assert rendered_width(browser, "#plot svg") > 600
    assert len(browser.find_elements(By.CSS_SELECTOR, "#plot svg rect")) >= 12
    assert "log10 max_abs_error_after_transient_rad" in browser.find_element(By.ID, "plot").text
    browser.find_element(By.LINK_TEXT, "rms_error_rad").click()
    wait.until(ec.url_contains("sort=rms_error_rad"))
    rows = browser.find_elements(By.CSS_SELECTOR, "#points tr")[1:]
    assert len(rows) == 12
    column = [h.text for h in browser.find_elements(By.CSS_SELECTOR, "#points tr th")].index("rms_error_rad")
    shown = [float(r.find_elements(By.TAG_NAME, "td")[column].text) for r in rows]
    assert shown == sorted(shown)
    best = min(r["metrics"]["rms_error_rad"] for r in grid_end["rows"])
    assert shown[0] == float(f"{best:.4e}")
    assert "log10 rms_error_rad" in browser.find_element(By.ID, "plot").text
    shoot(browser, shots, "sweep")
    browser.find_element(By.LINK_TEXT, "rms_error_rad").click()
    wait.until(ec.url_contains("order=desc"))
    rows = browser.find_elements(By.CSS_SELECTOR, "#points tr")[1:]
    shown = [float(r.find_elements(By.TAG_NAME, "td")[column].text) for r in rows]
    assert shown == sorted(shown, reverse=True)

    # One axis: the metric against it.
    browser.get(f"{server.url}/sweeps/{line.id}")
    wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "#plot svg")))
    assert "against gains.k2" in browser.find_element(By.ID, "plot").text
    assert len(browser.find_elements(By.CSS_SELECTOR, "#plot svg circle")) == 6
    shoot(browser, shots, "sweep-one-axis")


def test_design_and_margin_pages_render(server, browser, shots):
    with seasim.Client(server.url) as client:
        design = client.design({
            "name": "c and k2, heavy leg",
            "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}},
            "parameters": [{"path": "gains.c", "range": [3, 300], "log": True},
                           {"path": "gains.k2", "range": [3, 3000], "log": True}],
            "cases": [{"name": "nominal"}, {"name": "heavy", "overlay": {"plant": {"m": 3.0}}}],
            "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
            "budget": {"evaluations": 40},
        })
        margin = client.margin(
            {"duration_s": 2.0, "gains": {"set": "digital"}, "sampling": {"period_s": 1e-3},
             "disturbances": [{"kind": "step", "torque_nm": 1.0, "start_s": 1.2}]},
            0, 0.02, rel_tol=0.1, name="torque step")
        d = design.wait(timeout=300)
        m = margin.wait(timeout=300)
    wait = WebDriverWait(browser, 30)

    browser.get(server.url + "/")
    wait.until(ec.presence_of_element_located((By.ID, "searches")))
    assert len(browser.find_elements(By.CSS_SELECTOR, "#searches tr")) == 1 + 2

    # The design: the convergence plot drawn, the best candidate's cases with their jobs.
    browser.find_element(By.CSS_SELECTOR, f'a[href="/designs/{design.id}"]').click()
    wait.until(ec.presence_of_element_located((By.CSS_SELECTOR, "#plot svg")))
    assert rendered_width(browser, "#plot svg") > 600
    assert "best feasible objective against evaluations" in browser.find_element(By.ID, "plot").text
    best = d["best"]
    rows = browser.find_elements(By.CSS_SELECTOR, "#cases tr")[1:]
    assert len(rows) == 2
    for row, case in zip(rows, best["cases"]):
        cells = row.find_elements(By.TAG_NAME, "td")
        assert cells[0].text == case["name"] and cells[1].text == "succeeded"
        shown = float(cells[2].text)
        assert shown == float(f"{case['metrics']['max_abs_error_after_transient_rad']:.4e}")
    assert len(browser.find_elements(By.CSS_SELECTOR, "#cases a[href^='/jobs/']")) == 2
    assert len(browser.find_elements(By.CSS_SELECTOR, "#constraints tr")) == 2
    shoot(browser, shots, "design")

    # The margin: its answer and a row per run, each linked to its job.
    browser.get(f"{server.url}/margins/{margin.id}")
    wait.until(ec.presence_of_element_located((By.ID, "runs")))
    assert float(browser.find_element(By.ID, "margin").text) == float(f"{m['margin']:.4e}") or \
        float(browser.find_element(By.ID, "margin").text) == m["margin"]
    assert len(browser.find_elements(By.CSS_SELECTOR, "#runs tr")) == 1 + len(m["runs"])
    assert len(browser.find_elements(By.CSS_SELECTOR, "#runs a[href^='/jobs/']")) == len(m["runs"])
    shoot(browser, shots, "margin")


def test_a_running_job_page_refreshes_itself(server, browser):
    with seasim.Client(server.url) as client:
        job = client.submit({"duration_s": 600, "solver": {"kind": "rk4"}})
        browser.get(f"{server.url}/jobs/{job.id}")
        assert browser.find_elements(By.CSS_SELECTOR, 'meta[http-equiv="refresh"]')
        first = browser.find_element(By.TAG_NAME, "html")
        job.cancel()
        job.wait(timeout=60)
        # The next refresh (2 s) shows the job ended, and that page stays.
        WebDriverWait(browser, 15).until(ec.staleness_of(first))
        WebDriverWait(browser, 15).until(lambda b: "cancelled" in b.find_element(By.TAG_NAME, "body").text)
        assert not browser.find_elements(By.CSS_SELECTOR, 'meta[http-equiv="refresh"]')


def test_signing_in_with_the_token(token_server, browser, shots):
    wait = WebDriverWait(browser, 30)
    browser.get(token_server.url + "/")
    wait.until(ec.url_contains("/login"))
    browser.find_element(By.ID, "token").send_keys("not-it")
    browser.find_element(By.ID, "sign-in").click()
    wait.until(ec.presence_of_element_located((By.ID, "login-failed")))
    shoot(browser, shots, "login")
    browser.find_element(By.ID, "token").send_keys("page-token")
    browser.find_element(By.ID, "sign-in").click()
    wait.until(lambda b: b.current_url.rstrip("/") == token_server.url)
    assert "Recent work" in browser.find_element(By.TAG_NAME, "h1").text
    # The cookie also reads the API's JSON in this browser.
    browser.get(token_server.url + "/v1/jobs")
    assert '"total":0' in browser.find_element(By.TAG_NAME, "body").text.replace(" ", "")

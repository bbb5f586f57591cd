"""The Content-Security-Policy in a real browser (app.core.headers): the service's own inline
scripts carry the answer's nonce and run; a script smuggled into the same answer does not."""

from __future__ import annotations

from playwright.sync_api import Browser, Route

from tests.browser.helpers import LiveServer


def test_the_lot_page_draws_and_a_smuggled_script_does_not_run(
    browser: Browser, live_server: LiveServer
) -> None:
    context = browser.new_context()
    page = context.new_page()
    blocked: list[str] = []
    page.on("console", lambda m: blocked.append(m.text) if "Content Security" in m.text else None)
    page.goto(f"{live_server.url}/login?next=/lots/{live_server.lot_code}")
    page.fill("#username", live_server.username)
    page.fill("#password", live_server.password)
    page.click("button[type=submit]")
    page.wait_for_url(f"{live_server.url}/lots/{live_server.lot_code}")
    # The page's own figures are drawn by inline scripts: they ran under the policy.
    page.wait_for_selector(".plotly-graph-div .main-svg")
    assert not blocked, blocked

    def smuggle(route: Route) -> None:
        """The same answer, headers and all, with a script that has no nonce added."""
        response = route.fetch()
        body = response.text().replace("</main>", "<script>window.smuggled = 1</script></main>")
        route.fulfill(response=response, body=body)

    page.route(f"{live_server.url}/lots/{live_server.lot_code}", smuggle)
    page.goto(f"{live_server.url}/lots/{live_server.lot_code}")
    page.wait_for_selector(".plotly-graph-div .main-svg")  # the nonce'd scripts still run
    assert page.evaluate("window.smuggled") is None
    assert any("Content Security" in text for text in blocked), blocked
    context.close()

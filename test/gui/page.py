"""How the GUI's tests read and drive the page: its fields by label, tables, the 3-D canvas."""
import re

import numpy as np

# A row of viser's GUI: its label, then its input (XPath: a label's text may hold <wbr>).
ROW = ('xpath=//div[contains(@class, "mantine-Flex-root")]'
       '[./div//label[string(.) = "{label}"]]')


def field(page, label):
    """Return the visible input (or textarea) labelled `label`."""
    return page.locator(ROW.format(label=label)).filter(visible=True) \
        .locator('input, textarea').filter(visible=True).first


def type_into(page, label, text):
    """Replace the text of the field `label` and leave it (as a user tabs away)."""
    box = field(page, label)
    for _ in range(5):
        box.fill(text)
        box.press('Tab')
        # The page may still be taking the server's state in: typed again if it was undone.
        page.wait_for_timeout(200)
        if box.input_value() == text:
            return
    raise AssertionError(f'{label}: the page shows {box.input_value()!r}, not {text!r}')


def button(page, name):
    """Return the visible button named `name`."""
    return page.get_by_role('button', name=name, exact=True).filter(visible=True).first


def view(page, name):
    """Switch the page to the view `name` (Design, Bags, Live)."""
    page.locator(ROW.format(label='View')).get_by_role('button', name=name, exact=True).click()


def open_page(browser, url):
    """Open `url` in a new page of `browser` and wait for the Design view's status."""
    page = browser.new_page(viewport={'width': 1500, 'height': 1000})
    page.goto(url)
    # The view shown is the server's: a test before may have left another.
    page.locator(ROW.format(label='View')).get_by_role('button', name='Design', exact=True) \
        .click(timeout=30_000)
    page.get_by_text(re.compile(r'^(Planned in|Not planned)')).first.wait_for(timeout=30_000)
    return page


def status(page):
    """Return the Design view's status line (Planned in … or Not planned …)."""
    return page.get_by_text(re.compile(r'^(Planned in|Not planned)')).first.inner_text()


def metrics(page):
    """Return the metrics table as {method: {column: float}}."""
    table = page.locator('table').filter(visible=True).filter(has_text='path_angle').first
    header = [cell.strip() for cell in table.locator('th').all_inner_texts()]
    rows = {}
    for row in table.locator('tbody tr').all():
        cells = [cell.strip() for cell in row.locator('td').all_inner_texts()]
        rows[cells[0]] = {name: float(value) for name, value in zip(header[1:], cells[1:])}
    return rows


def scene_pixels(page):
    """Return the 3-D view's pixels as an array (a screenshot of its canvas)."""
    import io

    from matplotlib import image
    png = page.locator('canvas').first.screenshot()
    return image.imread(io.BytesIO(png), format='png')


def changed_fraction(before, after):
    """Return the fraction of pixels that differ between two screenshots."""
    return float(np.mean(np.any(np.abs(before - after) > 1e-3, axis=-1)))


def code_blocks(page, language):
    """Return the text of the page's visible code blocks of `language` (sh, yaml, text)."""
    return page.locator(f'pre.language-{language}').all_text_contents()

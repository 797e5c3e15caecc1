"""Write .dvc/plots/offline.html: DVC's plots page with Vega inlined, for offline use.

`dvc plots show` writes a page whose Vega-Lite plots load vega, vega-lite and
vega-embed from a CDN: on a vehicle laptop or a cluster node without internet the page
shows no plots. This template (`.dvc/config`: `plots.html_template`) carries the three
scripts inline instead, so `dvc_plots/index.html` works from disk. It leaves out
DVC's `{scripts}` placeholder, which is where DVC puts the CDN script tags.

The scripts come from the npm registry tarballs, checked against their published
sha512 integrity; the majors are the ones DVC's own page loads (vega 5, vega-lite 5,
vega-embed 6). Rerun after changing a version:

    .venv/bin/python tools/offline_plots_template.py
"""

from __future__ import annotations

import base64
import hashlib
import io
import tarfile
import urllib.request
from pathlib import Path

REGISTRY = "https://registry.npmjs.org"
# name, version, file inside the tarball, the registry's sha512 integrity of the tarball
PACKAGES = (
    ("vega", "5.33.1", "package/build/vega.min.js",
     "sha512-1fArfVDUqVbb5z8n+/nVQb+VNBzx8svY6CrsyTK4Ujm4yrd9I1auoKxBAPXLCavY1LcrbHUskQbGUP8gXOzyQw=="),
    ("vega-lite", "5.23.0", "package/build/vega-lite.min.js",
     "sha512-l4J6+AWE3DIjvovEoHl2LdtCUkfm4zs8Xxx7INwZEAv+XVb6kR6vIN1gt3t2gN2gs/y4DYTs/RPoTeYAuEg6mA=="),
    ("vega-embed", "6.29.0", "package/build/vega-embed.min.js",
     "sha512-PmlshTLtLFLgWtF/b23T1OwX53AugJ9RZ3qPE2c01VFAbgt3/GSNI/etzA/GzdrkceXFma+FDHNXUppKuM0U6Q=="),
)  # fmt: skip
OUT = Path(__file__).resolve().parents[1] / ".dvc" / "plots" / "offline.html"
PAGE = """<!DOCTYPE html>
<html>
<head>
    {{refresh_tag}}
    <title>DVC Plot</title>
    <!-- uwpose: written by tools/offline_plots_template.py; scripts inlined, no CDN.
{license}
    -->
{scripts}
    <style>
        table {{
            border-spacing: 15px;
        }}
    </style>
</head>
<body>
    {{plot_divs}}
</body>
</html>
"""


def fetch(name: str, version: str, member: str, integrity: str) -> tuple[str, str | None]:
    """The inlined script tag of one package, and its LICENSE text where it ships one."""
    url = f"{REGISTRY}/{name}/-/{name}-{version}.tgz"
    with urllib.request.urlopen(url, timeout=60) as response:
        tarball = response.read()
    digest = "sha512-" + base64.b64encode(hashlib.sha512(tarball).digest()).decode()
    if digest != integrity:
        raise SystemExit(f"{url}: sha512 {digest} differs from the published {integrity}")
    with tarfile.open(fileobj=io.BytesIO(tarball), mode="r:gz") as archive:
        script = archive.extractfile(member).read().decode("utf-8")
        names = archive.getnames()
        license_text = (
            archive.extractfile("package/LICENSE").read().decode("utf-8")
            if "package/LICENSE" in names
            else None
        )
    if "</script" in script:
        raise SystemExit(f"{url}: {member} contains '</script' and cannot be inlined")
    return f"    <!-- {name} {version} -->\n    <script>{script}</script>", license_text


def main() -> None:
    fetched = [fetch(*package) for package in PACKAGES]
    licence = next(text.strip() for _, text in fetched if text)
    # vega's tarball ships no LICENSE file; its package.json says BSD-3-Clause, the
    # licence of vega-lite and vega-embed: one text (but for a full stop), one holder.
    notice = "vega, vega-lite and vega-embed, BSD-3-Clause:\n" + licence
    page = PAGE.format(
        license=notice.replace("--", "- -"), scripts="\n".join(s for s, _ in fetched)
    )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(OUT)
    print(f"wrote {OUT} ({len(page) // 1024} KiB)")


if __name__ == "__main__":
    main()

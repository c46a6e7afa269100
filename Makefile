# envbake — `make demo` and `make test` do all the set-up (see README.md).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: install test demo bench clean

# Re-install when the venv is missing or the project's dependencies changed.
$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,cluster]'
	# An editable install byte-compiles nothing: do it now, so runs under PYTHONDONTWRITEBYTECODE
	# do not compile every module on every start (50 ms of a no-op build).
	$(PY) -m compileall -q envbake
	# npm packages for the tests, skipped where Node.js is missing: ktx-parse reads our KTX2 files;
	# puppeteer-core drives the system chromium (no browser download), in which three, filament and
	# @babylonjs/core load our files (tests/web).
	if command -v npm >/dev/null 2>&1; then \
	  PUPPETEER_SKIP_DOWNLOAD=1 npm install --silent --no-audit --no-fund --prefix $(VENV)/node ktx-parse@2.0.0 \
	    puppeteer-core@25.16.0 three@0.187.0 filament@1.53.4 @babylonjs/core@9.37.1 \
	    || echo "npm install of the test packages failed; their tests will skip"; \
	fi
	touch $(STAMP)

install: $(STAMP)

test: install
	$(PY) -m pytest -q

demo: install
	mkdir -p out
	$(VENV)/bin/envbake cubemap sample_hdris/sunset.exr -o out/sunset_cubemap.ktx2
	$(VENV)/bin/envbake info out/sunset_cubemap.ktx2
	$(VENV)/bin/envbake lut -o out/brdf_lut.ktx2
	$(VENV)/bin/envbake info out/brdf_lut.ktx2
	$(VENV)/bin/envbake sdf sample_meshes/torus.obj -o out/torus_sdf.ktx2
	$(VENV)/bin/envbake info out/torus_sdf.ktx2
	$(VENV)/bin/envbake prefilter sample_hdris/sunset.exr -o out/sunset_ibl --skybox
	$(VENV)/bin/envbake preview out/sunset_ibl --lut out/brdf_lut.ktx2 -o out/preview.png
	$(VENV)/bin/envbake preview out/torus_sdf.ktx2 -o out/shadows.png
	$(VENV)/bin/envbake preview out/brdf_lut.ktx2 -o out/lut.png
	$(VENV)/bin/envbake preview out/sunset_ibl --lut out/brdf_lut.ktx2 -o out/preview.html

# The benchmarks' reference tools (py360convert, Open3D, mesh2sdf) are only needed here.
bench: install
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) -m compileall -q envbake  # modules edited since the install: time them as a wheel runs them
	$(PY) bench/run.py

clean:
	rm -rf out build dist *.egg-info

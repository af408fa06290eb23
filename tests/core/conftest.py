import sys
from pathlib import Path

# Let the tests here import their helper modules (pytest runs with --import-mode=importlib).
sys.path.insert(0, str(Path(__file__).parent))

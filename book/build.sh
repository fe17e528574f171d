#!/usr/bin/env bash
# Builds the book with the pictures and outputs it shows made by the project itself, then
# mdbook: the robot tutorial followed in an empty folder (book/tutorial/run.sh), the
# exoskeleton chapters' commands in their short mode (book/exoskeleton/run.sh), and the other
# chapters' commands (book/chapters.sh: the quick start's weights run and the concepts
# chapter's pendulum in full, whose pictures the book shows, the rest in a short mode), and the
# console's screenshots (tests/console_pages.rs).
# About ten minutes after the release build (`cargo build --release`); mdbook on the PATH.
# The outputs and pictures are committed: `book/build.sh --quick` builds the book from them
# alone, in seconds, and a clone reads complete.
set -euo pipefail
book="$(cd "$(dirname "$0")" && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
case "${1:-}" in
  --quick) ;;
  "")
    "$book/tutorial/run.sh"
    "$book/exoskeleton/run.sh"
    "$book/chapters.sh"
    # The hardware chapter's pictures of the subject's monitor and the operator's console, taken
    # by the test that drives both pages in headless Chromium (Debian's chromium and
    # chromium-driver).
    (cd "$book/.." && MTPILCO_BOOK_SCREENSHOTS="$book/src/console" command cargo test --release --quiet \
      --test console_pages the_pages_follow_a_session)
    ;;
  *) echo "usage: book/build.sh [--quick]" >&2; exit 2 ;;
esac
# Warning-free: a missing include or a broken summary entry is a warning mdbook builds past.
mdbook build "$book" 2>&1 | tee "$work/mdbook.log"
if grep -q "WARN\|ERROR" "$work/mdbook.log"; then echo "mdbook warned (above)" >&2; exit 1; fi
# Every internal link and picture of the built pages resolves.
python3 "$book/check_links.py" "$book/book"

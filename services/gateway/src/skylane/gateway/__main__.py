import os

# The Rerun SDK allocates with mimalloc, which by default keeps freed pages for a while before returning them:
# the gateway's RSS crept up ~2.8 MB an episode over the first ten (183 -> 209 MB, recording every episode).
# Returned at once (MIMALLOC_PURGE_DELAY=0, read when the SDK's library loads), it is flat after the second
# episode (176 -> 187 -> 189 MB over ten; docs/reliability.md, "Leaks"). An operator's own value wins.
os.environ.setdefault("MIMALLOC_PURGE_DELAY", "0")

from skylane.gateway.service import main  # imports Rerun: after the allocator setting

raise SystemExit(main())

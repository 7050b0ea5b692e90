# A real VLM behind an OpenAI-compatible chat-completions endpoint (the paper used GPT-4o).
# The key is read from the environment variable named by openai.api_key_env and never written.
# For a local server: export OPENAI_BASE_URL=http://localhost:8000/v1 (the openai client's own
# variable; it overrides base_url below, --config and --set override it) or --set
# openai.base_url=…, and --set openai.model=NAME (vLLM, Ollama at :11434/v1, llama.cpp server);
# such servers need no key.
backend: openai
every_s: 0.25
frontiers:
  near: 1.5
  far: 5.0
  center_width: 1.2
  side_width: 2.0
  horizon_s: 3.0
map:
  sigma_frac: 0.03
openai:
  base_url: https://api.openai.com/v1
  model: gpt-4o
  api_key_env: OPENAI_API_KEY
  prompt: frontier_cot_v2    # people, low hazards, obstacles, dead ends (v1: people only)
  concurrency: 4
  rate_limit_per_s: 0        # 0 = unlimited; set it to your account's requests/s
  timeout_s: 60
  max_retries: 4
  backoff_s: 1.0
  backoff_max_s: 30
  max_answer_attempts: 3
  abort_after_failures: 20
  max_tokens: 600
  temperature: 0.0
  json_mode: false
  image_width: 640
  jpeg_quality: 90
  detail: auto

<?php
// Router for `php -S`: serves uploads from the test wiki's data folder, logs every request
// (with the User-Agent the server saw) and plays failure rules written by the tests.
// Rules: DATA/rules.json, a list of {"match": regex on the URI, "do": status|truncate|corrupt|
// redirect|delay, "times": N, "status": 429, "retry_after": "2", "location": URL, "ms": 50}.
$data = getenv('DOPPEL_WIKI_DATA');
$uri = $_SERVER['REQUEST_URI'];
$path = rawurldecode(parse_url($uri, PHP_URL_PATH));

$action = null;
$rulesFile = "$data/rules.json";
if (file_exists($rulesFile)) {
    $fp = fopen($rulesFile, 'c+');
    flock($fp, LOCK_EX);
    $rules = json_decode(stream_get_contents($fp), true) ?: [];
    foreach ($rules as $i => $rule) {
        if (($rule['times'] ?? 1) > 0 && preg_match($rule['match'], $uri)) {
            $rules[$i]['times'] = ($rule['times'] ?? 1) - 1;
            $action = $rule;
            break;
        }
    }
    ftruncate($fp, 0);
    rewind($fp);
    fwrite($fp, json_encode($rules));
    fflush($fp);
    flock($fp, LOCK_UN);
    fclose($fp);
}
$entry = [
    't' => microtime(true),
    'uri' => $uri,
    'ua' => $_SERVER['HTTP_USER_AGENT'] ?? '',
    'rule' => $action['do'] ?? null,
];
file_put_contents("$data/requests.log", json_encode($entry) . "\n", FILE_APPEND | LOCK_EX);

$do = $action['do'] ?? null;
if ($do === 'delay') {
    usleep((int)(1000 * $action['ms']));  // network latency, for benchmarks
}
if ($do === 'status') {
    http_response_code($action['status']);
    if (isset($action['retry_after'])) {
        header('Retry-After: ' . $action['retry_after']);
    }
    echo "test rule: status {$action['status']}\n";
    return true;
}
if ($do === 'redirect') {
    header('Location: ' . $action['location'], true, 302);
    return true;
}
if (str_starts_with($path, '/images/')) {
    $root = realpath("$data/images");
    $file = realpath($root . '/' . substr($path, strlen('/images/')));
    if ($file === false || !str_starts_with($file, $root) || !is_file($file)) {
        http_response_code(404);
        echo "not found\n";
        return true;
    }
    $bytes = file_get_contents($file);
    header('Content-Type: ' . (mime_content_type($file) ?: 'application/octet-stream'));
    if ($do === 'truncate') {
        // Promise the whole body, send half: the client sees the connection drop mid-body.
        header('Content-Length: ' . strlen($bytes));
        echo substr($bytes, 0, intdiv(strlen($bytes), 2));
        return true;
    }
    if ($do === 'corrupt') {
        // A complete HTTP answer whose image is cut short.
        $bytes = substr($bytes, 0, intdiv(strlen($bytes), 2));
    }
    header('Content-Length: ' . strlen($bytes));
    echo $bytes;
    return true;
}
return false;

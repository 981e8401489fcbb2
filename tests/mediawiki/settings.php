<?php
// Appended to the installer's LocalSettings.php by tests/mediawiki/wiki.py.
// DOPPEL_WIKI_DATA is the wiki's data folder (uploads, request log, rules, lag file).
$doppelData = getenv('DOPPEL_WIKI_DATA');
$wgEnableUploads = true;
$wgUseImageMagick = false;  // the installer finds a `convert` stand-in; GD makes thumbnails
$wgUploadDirectory = "$doppelData/images";
$wgUploadPath = "/images";
$wgFileExtensions = ['png', 'gif', 'jpg', 'jpeg', 'webp', 'svg', 'pdf', 'tif', 'tiff'];
$wgStrictFileExtensions = false;
$wgCheckFileExtensions = false;
$wgVerifyMimeType = false;
$wgGenerateThumbnailOnParse = true;
$wgShowExceptionDetails = true;
$wgMainCacheType = CACHE_NONE;
$wgParserCacheType = CACHE_NONE;
$wgJobRunRate = 0;
$wgRateLimits = [];

// Commons takes Artist and license from templates on the description page; core has no such
// metadata, so read "{{Meta|artist=...|license=...|license_url=...}}" from the page text.
$wgHooks['GetExtendedMetadata'][] = static function (
    &$combinedMeta, $file, $context, $single, &$maxCacheTime
) {
    $page = MediaWiki\MediaWikiServices::getInstance()->getWikiPageFactory()
        ->newFromTitle($file->getTitle());
    $content = $page->getContent();
    $text = $content ? ContentHandler::getContentText($content) : '';
    $fields = ['artist' => 'Artist', 'license' => 'LicenseShortName', 'license_url' => 'LicenseUrl'];
    foreach ($fields as $param => $key) {
        if (preg_match('/\|\s*' . $param . '\s*=\s*([^|}]*)/', $text, $m)) {
            $combinedMeta[$key] = ['value' => trim($m[1]), 'source' => 'test-wiki'];
        }
    }
    $maxCacheTime = 0;
    return true;
};
// Extended metadata is cached by sha1 for 30 days: never trust the cache here.
$wgHooks['ValidateExtendedMetadataCache'][] = static function ($timestamp, $file) {
    return false;
};
// Replication lag for maxlag tests: DATA/lag.json = {"lag": seconds, "times": n}.
$wgHooks['ApiMaxLagInfo'][] = static function (&$lagInfo) use ($doppelData) {
    $f = "$doppelData/lag.json";
    if (!file_exists($f)) {
        return true;
    }
    $fp = fopen($f, 'c+');
    flock($fp, LOCK_EX);
    $lag = json_decode(stream_get_contents($fp), true) ?: [];
    if (($lag['times'] ?? 0) > 0) {
        $lagInfo = ['host' => 'db-test', 'lag' => (float)$lag['lag'], 'type' => 'db'];
        $lag['times']--;
        ftruncate($fp, 0);
        rewind($fp);
        fwrite($fp, json_encode($lag));
    }
    flock($fp, LOCK_UN);
    fclose($fp);
    return true;
};
